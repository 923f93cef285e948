"""Stability analysis: the report passes for the shipped gains, catches a bad gain, and
analyses the loops the schema station runs (one builder, one config)."""

import contextlib
import dataclasses
import io
import json

import numpy as np
import pytest

from dexter_drake.app import stability
from dexter_drake.control_config import Gains
from dexter_drake.scenario import loads_scenario


@pytest.fixture(scope="module")
def report():
    return stability.report(samples=60)


def test_report_covers_every_controller_and_composite(report):
    names = " ".join(r.controller for r in report)
    for part in ("saccade(", "track(", "reach(", "touch(", "SEARCHTRACK", "REACHTOUCH"):
        assert part in names
    assert [r.name for r in report] == list(stability.ANALYSES)


def test_shipped_gains_are_stable(report):
    for r in report:
        assert r.stable, (r.controller, r.verdict, r.details)
        assert r.verdict == "stable"
        assert 0.0 < r.margin < 1.0
        assert all(np.hypot(*ev) < 1.0 for ev in r.eigenvalues)
        assert r.method.startswith("Linearize")


def test_saccade_is_proved_by_sos(report):
    (saccade,) = [r for r in report if r.name == "saccade"]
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
    assert dut.gains[dut.controller]["gain"] == gains.gain  # the report says what it analysed


def test_destabilised_saccade_fails_the_sos_proof():
    law = stability.head_saccade_law(gains=Gains(2.6, 1e-3, None))
    proved, _ = stability.sos_descent(law, np.array([0.3, -0.4]))
    assert not proved
    proved, _ = stability.sos_descent(stability.head_saccade_law(), np.array([0.3, -0.4]))
    assert proved


def test_task_modes_drop_unobservable_self_motion():
    A = np.diag([0.5, 1.0])  # mode 1.0 is a self-motion invisible to the task
    C = np.array([[1.0, 0.0]])
    np.testing.assert_allclose(stability.task_modes(A, C), [0.5])


#: A scenario whose control block differs from the defaults in every number compared below.
CONTROL = """
name: control_check
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: red_ball, colour: red, shape: ball, position: [0.5, 0.2, 0.79], size: [0.04]}
control:
  head: {period: 0.1, offset: 0.002, track: {gain: 0.11, damping: 15.0, max_step: 0.09},
         saccade: {gain: 0.12, damping: 0.002, max_step: 0.14}, nullspace_damping: 0.002}
  arm: {period: 0.05, offset: 0.001, reach: {gain: 0.25, damping: 0.02, max_step: 0.025},
        touch: {gain: 0.07, damping: 0.4, max_step: 0.02, per_joint: true}, contact_stiffness: 4000.0,
        composition_ratio: 0.1, touch_arm_weight: 0.06}
"""


def _timing(system):
    event = system.GetUniquePeriodicDiscreteUpdateAttribute()
    return event.period_sec(), event.offset_sec()


def test_schema_station_and_stability_loops_are_built_alike():
    """Periods, offsets, gains and composition read back from the built schema stations and
    the built stability loops of one scenario (not from its config) are the same."""
    from dexter_drake.diagrams import stability_loops as L
    from dexter_drake.diagrams.schema import make_schema_station
    from dexter_drake.policy_io import load_shipped_policy

    sc = loads_scenario(CONTROL)
    policy = load_shipped_policy("REACHTOUCH")
    ss = make_schema_station(sc, "REACHTOUCH", "red", policy.learner, policy.params)
    head, plant, camera = stability._head_setup(sc)
    head_loop = L.head_loop(head, plant, camera, [0.8, 0.0, 1.0])
    arm, arm_plant = stability._limb_setup(sc)
    limb_loop = L.limb_loop(arm, arm_plant, [0.5, 0.2, 0.5], [0.5, 0.2, 0.4])

    # The head: the loop's one update runs at the period of the station's head reference,
    # and every head controller and predicate at that period and the controllers' offset
    # (the loop's model updates at offset 0: Linearize needs it; the shift is a time shift).
    assert _timing(head_loop.motor) == (0.1, 0.0)
    timing = (0.1, head_loop.head.tracks["track"].offset)
    assert timing == pytest.approx((0.1, 0.002))
    assert _timing(ss.head.reference) == timing
    for key in ("track", "saccade"):
        run, analysed = ss.head.controllers[key], head_loop.head.controllers[key]
        assert (run.period, run.offset) == (analysed.period, analysed.offset) == timing
        assert _timing(ss.head.predicates[key]) == timing
        assert run.law.gains == analysed.law.gains
    assert _timing(ss.head.saccade) == timing  # its retargeting state
    assert ss.head.tracks["track"].law.gains.gain == 0.11
    assert ss.head.composite.nullspace_damping == head_loop.head.composite.nullspace_damping == 0.002
    assert ss.head.composite.ratio == head_loop.head.composite.ratio

    # A limb: REACHTOUCH's right limb against the limb loop.
    limb = ss.limbs["right"]
    timing = (_timing(limb_loop.motor)[0], limb_loop.limb.touch.offset)
    assert timing == pytest.approx((0.05, 0.001))
    for r in ("right_arm", "right_hand"):
        assert _timing(limb.references[r]) == timing
    for key in ("reach", "touch"):
        run, analysed = limb.controllers[key], limb_loop.limb.controllers[key]
        assert (run.period, run.offset) == (analysed.period, analysed.offset) == timing
        assert _timing(limb.predicates[key]) == timing
        assert run.law.gains == analysed.law.gains
    touch, analysed_touch = limb.touch.law, limb_loop.limb.touch.law
    assert touch.params.stiffness == analysed_touch.params.stiffness == 4000.0
    assert analysed_touch.params.stiffness == limb_loop.contact._k  # the analysis ball is as stiff
    np.testing.assert_array_equal(touch.increment_weights, analysed_touch.increment_weights)
    assert limb.composite.ratio == limb_loop.limb.composite.ratio == 0.1
    # The schema's decisions and the reach's approach reference tick at the layers' periods.
    assert ss.policy.period == 0.05 and ss.sub_policies["SEARCHTRACK"].period == 0.1
    assert _timing(ss.binding)[0] == 0.05
    for ref in limb.approaches.values():
        assert _timing(ref)[0] == 0.05


def test_changing_the_head_period_changes_the_reported_period_and_eigenvalues():
    default = stability.analyse_saccade(loads_scenario("name: a"))
    slow_sc = loads_scenario("name: b\ncontrol: {head: {period: 0.1, offset: 0.002}}")
    slow = stability.analyse_saccade(slow_sc)
    assert (default.period_s, default.offset_s) == (0.04, 0.0)
    assert (slow.period_s, slow.offset_s) == (0.1, 0.002)
    assert not np.allclose(default.eigenvalues, slow.eigenvalues)
    assert slow.stable and default.stable


def test_cli_json_lists_each_loop_with_period_gains_and_eigenvalues(tmp_path):
    from dexter_drake.app.cli import main

    path = tmp_path / "slow_head.yaml"
    path.write_text("name: slow_head\ncontrol: {head: {period: 0.1, offset: 0.002}}\n")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["stability", "--json", "--scenario", str(path), "--only", "saccade", "track",
                     "--samples", "10"])
    rows = json.loads(out.getvalue())
    assert code == 0
    assert [r["name"] for r in rows] == ["saccade", "track"]
    for r in rows:
        assert r["period_s"] == 0.1 and r["offset_s"] == 0.002
        assert isinstance(r["stable"], bool) and r["stable"]
        (g,) = r["gains"].values()
        assert set(g) == {f.name for f in dataclasses.fields(Gains)}
        assert r["eigenvalues"] and all(len(ev) == 2 for ev in r["eigenvalues"])
        assert r["method"] and r["region"] and isinstance(r["margin"], float)


def test_cli_rejects_unknown_analysis(capsys):
    from dexter_drake.app.cli import main

    assert main(["stability", "--only", "nonsense"]) == 2
    assert "unknown analysis" in capsys.readouterr().err


def test_cli_rejects_a_bad_control_block(tmp_path, capsys):
    from dexter_drake.app.cli import main

    path = tmp_path / "bad.yaml"
    path.write_text("name: bad\ncontrol: {head: {period: 0.0}}\n")
    assert main(["stability", "--scenario", str(path), "--only", "saccade"]) == 2
    assert "control.head.period" in capsys.readouterr().err
