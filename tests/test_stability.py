"""Stability analysis: the report passes for the shipped gains and catches a bad gain."""

import io
import json
import contextlib

import numpy as np
import pytest

from dexter_drake.app import stability
from dexter_drake.systems.controllers import Gains


@pytest.fixture(scope="module")
def report():
    return stability.report(samples=60)


def test_report_covers_every_controller_and_composite(report):
    names = " ".join(r.controller for r in report)
    for part in ("saccade(", "track(", "reach(", "touch(", "SEARCHTRACK", "REACHTOUCH"):
        assert part in names
    assert len(report) == len(stability.ANALYSES)


def test_shipped_gains_are_stable(report):
    for r in report:
        assert r.stable, (r.controller, r.verdict, r.details)
        assert r.verdict == "stable"
        assert 0.0 < r.margin < 1.0
        assert all(np.hypot(*ev) < 1.0 for ev in r.eigenvalues)
        assert r.method.startswith("Linearize")


def test_saccade_is_proved_by_sos(report):
    (saccade,) = [r for r in report if r.controller.startswith("saccade")]
    assert "SOS" in saccade.method and saccade.details["sos_proved"]


@pytest.mark.parametrize("analyse,gains", [
    (stability.analyse_saccade, Gains(2.6, 1e-3, None)),
    (stability.analyse_reach, Gains(3.0, 0.03, None)),
])
def test_destabilised_gain_is_reported_not_stable(analyse, gains):
    kwargs = {} if analyse is stability.analyse_saccade else {"samples": 20}
    dut = analyse(gains=gains, **kwargs)
    assert not dut.stable
    assert dut.verdict in ("unstable", "not proven")
    assert dut.margin < 0.0  # a task mode outside the unit circle


def test_destabilised_saccade_fails_the_sos_proof():
    law = stability.saccade_law(Gains(2.6, 1e-3, None))
    proved, _ = stability.sos_descent(law, np.array([0.3, -0.4]))
    assert not proved
    proved, _ = stability.sos_descent(stability.saccade_law(), np.array([0.3, -0.4]))
    assert proved


def test_task_modes_drop_unobservable_self_motion():
    A = np.diag([0.5, 1.0])  # mode 1.0 is a self-motion invisible to the task
    C = np.array([[1.0, 0.0]])
    np.testing.assert_allclose(stability.task_modes(A, C), [0.5])


def test_cli_json_lists_controller_method_stable():
    from dexter_drake.app.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["stability", "--json", "--only", "saccade", "track", "--samples", "10"])
    rows = json.loads(out.getvalue())
    assert code == 0
    assert [r["controller"].split("(")[0] for r in rows] == ["saccade", "track"]
    for r in rows:
        assert isinstance(r["stable"], bool) and r["stable"]
        assert r["method"] and r["region"] and isinstance(r["margin"], float)


def test_cli_rejects_unknown_analysis(capsys):
    from dexter_drake.app.cli import main

    assert main(["stability", "--only", "nonsense"]) == 2
    assert "unknown analysis" in capsys.readouterr().err
