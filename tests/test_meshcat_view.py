"""What `dexter-drake view` shows: a front view a browser renders, a live server that stays up."""

import os
import re
import shutil
import signal
import subprocess
import sys
import urllib.request

import numpy as np
import pytest

from dexter_drake.colours import COLOURS
from dexter_drake.diagrams.station import front_camera
from dexter_drake.scenario import resolve_scenario

ENV = dict(os.environ, DRAKE_ALLOW_NETWORK="meshcat")
BROWSER = next((b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)


def test_front_camera_looks_back_at_the_robot_over_the_table():
    scenario = resolve_scenario("three-objects")
    camera, target = front_camera(scenario)
    table = next(o for o in scenario.objects if o.shape == "table")
    assert camera[0] > table.position[0] + table.size[0] / 2  # beyond the table's far edge
    assert target[0] < table.position[0]  # looking back toward the torso
    assert camera[2] > table.position[2] and abs(camera[1]) < 0.5 * (camera[0] - target[0])


def _record(path) -> None:
    done = subprocess.run([sys.executable, "-m", "dexter_drake.app.cli", "view", "station", "--duration",
                           "0.05", "--rate", "0", "--record", str(path)], capture_output=True, text=True,
                          timeout=300, env=ENV)
    assert done.returncode == 0, done.stderr
    assert "half spaces" not in done.stderr  # the floor is a box: no deformable-contact warning


def _hue_mask(rgb: np.ndarray, name: str) -> np.ndarray:
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(rgb[..., :3].astype(float) / 255.0)
    c = COLOURS[name]
    lo, hi = c.hue_range_deg
    hue = hsv[..., 0] * 360.0
    in_band = (hue >= lo) | (hue <= hi) if lo > hi else (hue >= lo) & (hue <= hi)
    return in_band & (hsv[..., 1] >= c.min_saturation) & (hsv[..., 2] >= c.min_value)


@pytest.mark.skipif(BROWSER is None, reason="no headless browser (apt-get install chromium)")
def test_recording_shows_table_and_balls_from_the_front_in_a_browser(tmp_path):
    from matplotlib import image as mpimg

    html, shot = tmp_path / "station.html", tmp_path / "station.png"
    _record(html)
    # Its own profile (no hand-off to another running browser); no --virtual-time-budget,
    # which stalls on a loaded machine: the replay draws its first frame on load.
    done = subprocess.run([BROWSER, "--headless", "--no-sandbox", "--disable-gpu",
                           "--disable-background-networking", f"--user-data-dir={tmp_path / 'profile'}",
                           "--window-size=800,600", f"--screenshot={shot}", html.as_uri()],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0 and shot.is_file(), done.stderr[-2000:]
    rgb = (mpimg.imread(shot)[..., :3] * 255).astype(np.uint8)
    share = {name: _hue_mask(rgb, name).mean() for name in ("green", "red", "yellow", "blue")}
    assert share["green"] > 0.02, share  # the table top, large in the frame
    for ball in ("red", "yellow", "blue"):
        assert share[ball] > 5e-5, share
    # From the front (+x, looking back), +y is to the right: the red ball (y = +0.22)
    # right of the yellow (0) right of the blue (-0.22). From the side they would overlap.
    x = {b: np.nonzero(_hue_mask(rgb, b))[1].mean() for b in ("red", "yellow", "blue")}
    assert x["blue"] + 10 < x["yellow"] < x["red"] - 10, x


def test_live_view_keeps_serving_until_interrupted():
    dut = subprocess.Popen([sys.executable, "-m", "dexter_drake.app.cli", "view", "station", "--duration",
                            "0.05", "--rate", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=ENV)
    try:
        url = None
        for line in dut.stdout:
            if "until you press Ctrl+C" in line:
                url = re.search(r"(http://\S+)", line).group(1)
                break
        assert url, dut.stderr.read() if dut.poll() is not None else "no serving line"
        assert dut.poll() is None  # the simulation is over, the server is up
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b"meshcat" in page.read().lower()
        dut.send_signal(signal.SIGINT)
        out, err = dut.communicate(timeout=60)
        assert dut.returncode == 0 and "stopped the Meshcat server" in out, (out, err[-2000:])
    finally:
        if dut.poll() is None:
            dut.kill()
            dut.wait()


def test_joint_sliders_cover_every_joint_of_every_resource():
    from pydrake.geometry import Meshcat

    from dexter_drake.app.cli_station import with_joint_sliders
    from dexter_drake.diagrams.station import make_station

    meshcat = Meshcat()
    station = make_station(resolve_scenario("station"), meshcat, cameras=False)
    diagram, sliders = with_joint_sliders(station, meshcat)
    names = set(meshcat.GetSliderNames())
    for resource, res in station.info.resources.items():
        for joint in res.joint_names:
            assert f"{joint}/{resource}" in names, (joint, resource)
    robot = {n for n in names if n.split("/")[1] in station.info.resources}
    assert len(robot) == sum(station.plant.num_positions(r.model_instance)
                             for r in station.info.resources.values())
    q = sliders.Run(diagram, timeout=0.01)
    assert q.shape == (station.plant.num_positions(),)
