"""The example scripts say what happened in words a reader can follow."""

import re
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_explore_sampled_reports_quiescence_in_words():
    done = subprocess.run([sys.executable, str(EXAMPLES / "explore_sampled.py"), "--scenario", "three-objects",
                           "--actions", "6"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = [line for line in done.stdout.splitlines() if "samples, Sigma" in line]
    assert len(lines) == 3
    assert "never executions" not in done.stdout
    for line in lines:
        assert re.search(r"first quiescent after \d+ executions$|never quiescent in this trial$", line), line
    assert any("never quiescent" in line for line in lines)  # 6 actions: some model has not settled


def _module(name):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_run_controller_starts_the_head_inside_its_tilt_range():
    """The old default start (tilt -0.78) sat at the tilt limit (-0.785) looking at a ball the
    head could not centre; the start now stays 0.1 rad inside the range, beside the ball."""
    from dexter_drake.diagrams.station import make_station
    from dexter_drake.scenario import resolve_scenario

    head = make_station(resolve_scenario("station"), cameras=False).info.resources["head"]
    rc = _module("run_controller")
    for ball in [(0.8, 0.2), (0.4, -0.3), (0.95, 0.0)]:
        pan, tilt = rc.head_start(ball)
        assert head.position_lower[1] + 0.09 < tilt < head.position_upper[1] - 0.09, (ball, tilt)
        assert head.position_lower[0] < pan < head.position_upper[0]
