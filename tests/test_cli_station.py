"""`dexter-drake graph` and `dexter-drake view`, and bad scenario files."""

import base64
import os
import re
import subprocess
import sys

import pytest

from dexter_drake.app import cli

GOOD = """\
name: good
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: red_ball, colour: red, shape: ball, position: [0.50, 0.22, 0.79], size: [0.04]}
"""
BAD = {
    "unknown_colour": (GOOD.replace("colour: red", "colour: mauve"), "objects[1].colour"),
    "nan_position": (GOOD.replace("[0.50, 0.22, 0.79]", "[.nan, 0.22, 0.79]"), "objects[1].position"),
    "misspelt_key": (GOOD.replace("position: [0.50", "postion: [0.50"), "objects[1].postion"),
    "broken_yaml": (GOOD.replace("size: [0.04]}", "size: [0.04]"), None),
}


def _run(*args):
    return subprocess.run([sys.executable, "-m", "dexter_drake.app.cli", *args], capture_output=True,
                          text=True, timeout=300, env=dict(os.environ, DRAKE_ALLOW_NETWORK="meshcat"))


def test_graph_writes_svg_naming_plant_and_motor_units(tmp_path, capsys):
    out = tmp_path / "station.svg"
    dut = cli.main(["graph", "station", "--out", str(out), "--depth", "1"])
    assert dut == 0
    text = out.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text
    assert "name=plant" in text and "MultibodyPlant" in text
    assert "name=motor_units" in text
    assert "name=left_camera" in text


def test_graph_writes_dot_and_png(tmp_path):
    dot = tmp_path / "station.dot"
    assert cli.main(["graph", "station", "--out", str(dot), "--depth", "0"]) == 0
    assert dot.read_text().startswith("digraph")
    full = tmp_path / "full.dot"  # no --depth: every nested diagram drawn
    assert cli.main(["graph", "station", "--out", str(full)]) == 0
    assert "rgbd_sensor" in full.read_text() and "rgbd_sensor" not in dot.read_text()
    png = tmp_path / "station.png"
    assert cli.main(["graph", "station", "--out", str(png), "--depth", "1"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_graph_rejects_unknown_target_and_format(tmp_path, capsys):
    assert cli.main(["graph", "nothing", "--out", str(tmp_path / "x.svg")]) == 2
    assert "unknown graph target" in capsys.readouterr().err
    assert cli.main(["graph", "station", "--out", str(tmp_path / "x.pdf")]) == 2
    assert "--out" in capsys.readouterr().err
    assert not (tmp_path / "x.pdf").exists()


def _recorded_commands(html: str) -> bytes:
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return b"".join(base64.b64decode(b) for b in blobs)


@pytest.mark.render
def test_view_records_html_with_the_model_geometry_and_writes_images(tmp_path):
    record = tmp_path / "station.html"
    dut = _run("view", "station", "--duration", "0.2", "--rate", "0", "--record", str(record),
               "--images", str(tmp_path / "img"))
    assert dut.returncode == 0, dut.stderr
    html = record.read_text()
    assert html.startswith("<!DOCTYPE html>")
    commands = _recorded_commands(html)
    assert b"set_object" in commands and b"animation" in html.encode()
    # Geometry of each part of Dexter and of the scene, by name.
    for name in (b"left_arm", b"right_arm", b"upper_arm", b"palm_shell", b"load_cell",
                 b"head", b"camera_bar", b"table_top", b"red_ball", b"blue_ball"):
        assert name in commands, name
    for camera in ("left_camera", "right_camera"):
        png = (tmp_path / "img" / f"{camera}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenario_is_one_line_naming_file_and_field(tmp_path, capsys, case):
    text, field = BAD[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    dut = cli.main(["graph", "station", "--scenario", str(path), "--out", str(tmp_path / "g.svg")])
    assert dut == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(path) in err
    if field:
        assert field in err
    else:
        assert "broken YAML" in err
    assert not (tmp_path / "g.svg").exists()


@pytest.mark.parametrize("case", ["misspelt_key", "broken_yaml"])
def test_bad_scenario_exits_2_without_traceback(tmp_path, case):
    text, field = BAD[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    for args in (["graph", "station", "--out", str(tmp_path / "g.svg")],
                 ["view", "station", "--duration", "0.1"]):
        dut = _run(*args, "--scenario", str(path))
        assert dut.returncode == 2
        assert "Traceback" not in dut.stderr
        lines = dut.stderr.strip().splitlines()
        assert len(lines) == 1 and str(path) in lines[0]
        if field:
            assert field in lines[0]


def _svg_size_pt(text: str) -> tuple[float, float]:
    m = re.search(r'<svg width="([\d.]+)pt" height="([\d.]+)pt"', text)
    return float(m.group(1)), float(m.group(2))


def test_exploration_graph_defaults_to_a_readable_size(tmp_path):
    """Depth 1, top to bottom: about square and under 4,000 pt a side (drawn whole and
    left to right it is over 9,000 pt wide)."""
    out = tmp_path / "exploration.svg"
    assert cli.main(["graph", "exploration", "--out", str(out)]) == 0
    width, height = _svg_size_pt(out.read_text())
    assert width <= 4000 and height <= 4000, (width, height)
    assert 0.5 < width / height < 2.0
    wide = tmp_path / "wide.svg"
    assert cli.main(["graph", "exploration", "--out", str(wide), "--depth", "-1", "--rank", "LR"]) == 0
    assert _svg_size_pt(wide.read_text())[0] > 2 * width
