"""Schemas on the simulated station: cameras, controllers, predicates and contact physics."""

import numpy as np
import pytest

from dexter_drake.policy_io import load_shipped_policy
from dexter_drake.predicate import Predicate
from dexter_drake.schema import REACHTOUCH, SEARCHTRACK, Outcome, matches_reference

pytestmark = pytest.mark.physics


@pytest.fixture(scope="module")
def searchtrack_runner():
    from dexter_drake.diagrams.schema_runs import RobotSchemaRunner

    return RobotSchemaRunner(load_shipped_policy("SEARCHTRACK"), "green", "table")


def test_shipped_searchtrack_policy_was_learned_on_the_robot_and_is_fig2():
    dut = load_shipped_policy("SEARCHTRACK")
    assert dut.mode == "robot" and dut.colour == "green"
    assert matches_reference(SEARCHTRACK, dut.greedy), dut.greedy
    assert len(dut.curve) == dut.episodes


def test_searchtrack_finds_and_tracks_the_table_from_10_blind_starts(searchtrack_runner):
    rng = np.random.default_rng(2009)
    outcomes = []
    for _ in range(10):
        # Looking above the horizon, to either side: the table is out of view.
        head = [float(rng.uniform(-1.2, 1.2)), float(rng.uniform(0.15, 0.4))]
        dut = searchtrack_runner.run(head=head)
        assert dut.features == [], f"the table was in view from {head}"
        policy = searchtrack_runner.station.policy
        context = searchtrack_runner.last_simulator.get_context()
        predicate = policy.GetOutputPort("predicate").Eval(policy.GetMyContextFromRoot(context))[0]
        outcomes.append((dut.outcome, Predicate.from_value(predicate), dut.mmi_reward))
    assert outcomes == [(Outcome.SUCCESS, Predicate.QUIESCENT, 1.0)] * 10


def test_searchtrack_features_are_f_s_when_in_view(searchtrack_runner):
    dut = searchtrack_runner.run(head=[0.0, -0.75])  # home: looking down at the table
    assert dut.outcome == Outcome.SUCCESS
    assert len(dut.features) == 5  # [u, v, u_dot, v_dot, gamma_u]
    u, v, _, _, area = dut.features
    assert 0 <= u < 320 and 0 <= v < 240 and area > 100


@pytest.fixture(scope="module")
def reachtouch_runner():
    from dexter_drake.diagrams.schema_runs import RobotSchemaRunner

    # The shipped REACHTOUCH policy, learned on the robot, over the learned SEARCHTRACK.
    return RobotSchemaRunner(load_shipped_policy("REACHTOUCH"), "red", "station")


def test_shipped_reachtouch_policy_was_learned_on_the_robot_and_is_fig2():
    dut = load_shipped_policy("REACHTOUCH")
    assert dut.mode == "robot" and dut.colour == "red" and dut.episodes == len(dut.curve) == 150
    assert matches_reference(REACHTOUCH, dut.greedy), dut.greedy
    assert dut.params.signal_loss_hold == 0.5


def test_reachtouch_beyond_reach_is_a_failure(reachtouch_runner):
    dut = reachtouch_runner.run(placement=[0.95, 0.0, 0.79])
    assert dut.outcome == Outcome.FAILURE
    assert dut.mmi_reward == 0.0
    assert dut.transitions[-1].next_state[1] == "1"  # c_reach quiesced ...
    assert dut.transitions[-1].next_state[2] in "-X"  # ... without contact
    assert len(dut.features) == 7  # [x, y, z, x_dot, y_dot, z_dot, gamma_x]
    assert dut.features[0] == pytest.approx(0.95, abs=0.03)


def test_reachtouch_without_a_red_object_is_undefined():
    from dexter_drake.diagrams.schema_runs import RobotSchemaRunner

    dut = RobotSchemaRunner(load_shipped_policy("REACHTOUCH"), "red", "table").run()
    assert dut.outcome == Outcome.UNDEFINED
    assert dut.features == [] and dut.mmi_reward == 0.0
    assert [t.action for t in dut.transitions][-1] == REACHTOUCH.action_index("searchtrack")


def test_reachtouch_red_succeeds_in_18_of_20_reachable_placements(reachtouch_runner):
    """At least 90 % with the expected arm. Placements near the torso on the left are the
    marginal ones (the ball slides past the fingertips onto the distal links, which have
    no load cell; docs/closing_the_loop.md "Live plant outputs"), so the rate is measured
    on 20 placements, not 10: one marginal outcome alone cannot decide it."""
    rng = np.random.default_rng(4)
    results = []
    for _ in range(20):
        placement = [float(rng.uniform(0.42, 0.6)), float(rng.choice([-1, 1]) * rng.uniform(0.12, 0.3)), 0.79]
        dut = reachtouch_runner.run(placement=placement)
        expected = "left_arm" if placement[1] > 0 else "right_arm"
        results.append(dut.outcome == Outcome.SUCCESS and dut.arm == expected)
    assert sum(results) >= 18


def test_reachtouch_green_touches_the_table_and_the_touch_lifts_the_pinned_fingertip():
    from dexter_drake.diagrams.schema_runs import RobotSchemaRunner

    # The policy learned on red balls, run on the table's green (as in experiment 1).
    runner = RobotSchemaRunner(load_shipped_policy("REACHTOUCH"), "green", "table")
    dut = runner.run()
    assert dut.outcome == Outcome.SUCCESS and dut.mmi_reward == 1.0
    assert dut.arm in ("left_arm", "right_arm")
    assert dut.transitions[-1].next_state[1:] == "11"  # c_reach and c_touch quiesced
    # The success is a contact force from the physics: a fingertip presses on the table
    # with about the reference force (2 N), not the 16 N the arm pinned it with when the
    # touch moved the fingers only.
    station = runner.station.station
    context = station.diagram.GetMyContextFromRoot(runner.last_simulator.get_context())
    hand = dut.arm.replace("_arm", "_hand")
    forces = np.linalg.norm(np.reshape(station.diagram.GetOutputPort(f"{hand}.fingertip_forces").Eval(context),
                                       (-1, 3)), axis=1)
    assert forces.max() == pytest.approx(2.0, abs=1.0), forces


def test_run_schema_json_line(capsys):
    import json

    from dexter_drake.app.cli import main

    assert main(["run-schema", "SEARCHTRACK(green)", "--scenario", "table", "--seed", "3", "--json"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("{")]
    assert len(lines) == 1
    dut = json.loads(lines[0])
    assert set(dut) == {"schema", "outcome", "mmi_reward", "duration_s", "arm", "features"}
    assert dut["schema"] == "SEARCHTRACK(green)" and dut["outcome"] == "success"
    assert dut["mmi_reward"] == 1.0 and dut["duration_s"] > 0 and dut["arm"] == ""
    assert len(dut["features"]) in (0, 5)


def test_gaze_at_puts_the_target_in_both_images(reachtouch_runner):
    """REACHTOUCH learning's in-view starts: the head turns to the placement and centres
    it between the cameras, at the corners of PLACEMENT_RANGE too."""
    from dexter_drake.diagrams.schema_runs import PLACEMENT_RANGE, gaze_at

    ss = reachtouch_runner.station
    context = ss.diagram.CreateDefaultContext()
    plant = ss.station.plant
    home = ss.station.info.resources["head"].home[:2]
    (x0, x1), (y0, y1) = PLACEMENT_RANGE
    for target in ([x0, y1, 0.79], [x1, y0, 0.79], [x0, y0, 0.79]):
        q = gaze_at(ss, context, target, home)
        assert q != pytest.approx(list(home), abs=0.05)
        pixels = []
        for name, cam in ss.station.info.cameras.items():
            X_WC = plant.GetFrameByName(cam.frame).CalcPoseInWorld(plant.GetMyContextFromRoot(context))
            p = X_WC.inverse().multiply(np.asarray(target, float))
            u, v = cam.fx * p[0] / p[2] + cam.cx, cam.fy * p[1] / p[2] + cam.cy
            assert p[2] > 0 and 0 <= u < cam.width and 0 <= v < cam.height, (target, name, u, v)
            pixels.append(u)
        assert abs(np.mean(pixels) - cam.cx) < 0.1 * cam.width  # centred between the two cameras
