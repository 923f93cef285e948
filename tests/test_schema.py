"""Schemas as MDPs over predicate states: definitions, MMI, outcomes, the SchemaPolicy system."""

import math

import numpy as np
import pytest

from dexter_drake.mmi import measures_environment, mmi_reward
from dexter_drake.predicate import Predicate, parse_state
from dexter_drake.schema import (REACHTOUCH, SEARCHTRACK, Outcome, bind_arm, get_schema, matches,
                                 outcome_from_code, OUTCOME_CODES, schema_predicate)
from dexter_drake.schema_learning import (LearningParams, new_learner, schema_step, start_execution,
                                          stop_execution)


def test_fig2_state_and_action_spaces():
    assert SEARCHTRACK.component_names == ("saccade", "track")
    assert REACHTOUCH.component_names == ("searchtrack", "reach", "touch")
    assert "saccade◁track" in SEARCHTRACK.action_names
    assert SEARCHTRACK.action_label("saccade◁track") == "c_saccade ◁ c_track"
    assert REACHTOUCH.action_label("reach◁touch") == "c_reach ◁ c_touch"
    assert REACHTOUCH.action_label("searchtrack") == "SEARCHTRACK"
    assert get_schema("reachtouch") is REACHTOUCH
    with pytest.raises(KeyError, match="known"):
        get_schema("GRASP")


def test_mmi_rewards_only_environmental_quiescence():
    # SEARCHTRACK: track is visual, saccade proprioceptive.
    assert measures_environment(SEARCHTRACK) == {"saccade": False, "track": True}
    assert mmi_reward(SEARCHTRACK, "00", "01") == 1.0
    assert mmi_reward(SEARCHTRACK, "00", "10") == 0.0  # the saccade quiescing earns nothing
    assert mmi_reward(SEARCHTRACK, "01", "01") == 0.0  # staying quiescent is not a new event
    # REACHTOUCH: touch is tactile; reach (palm kinematics) and the sub-schema give nothing.
    assert measures_environment(REACHTOUCH) == {"searchtrack": False, "reach": False, "touch": True}
    assert mmi_reward(REACHTOUCH, "X00", "X01") == 1.0
    assert mmi_reward(REACHTOUCH, "X0-", "X1-") == 0.0
    assert mmi_reward(REACHTOUCH, "0XX", "1XX") == 0.0
    with pytest.raises(ValueError):
        mmi_reward(REACHTOUCH, "X0", "X01")


def test_outcome_rules_of_fig2():
    assert SEARCHTRACK.outcome("01").outcome == Outcome.SUCCESS
    assert SEARCHTRACK.outcome("0-") is None
    assert REACHTOUCH.outcome("X01").outcome == Outcome.SUCCESS
    assert REACHTOUCH.outcome("X11").outcome == Outcome.SUCCESS
    assert REACHTOUCH.outcome("X1-").outcome == Outcome.FAILURE  # reach quiesced without contact
    assert REACHTOUCH.outcome("-XX").outcome == Outcome.UNDEFINED  # SEARCHTRACK found nothing
    assert REACHTOUCH.outcome("X0-") is None
    assert REACHTOUCH.outcome("X1X") is None  # reach alone quiesced: touch never ran
    assert matches("?1[X-]", "01-") and not matches("?1[X-]", "010")


def test_schema_predicate_and_codes():
    assert schema_predicate(False, None) == Predicate.UNKNOWN
    assert schema_predicate(True, None) == Predicate.TRANSIENT
    assert schema_predicate(False, Outcome.SUCCESS) == Predicate.QUIESCENT
    assert schema_predicate(False, Outcome.UNDEFINED) == Predicate.UNDEFINED
    assert schema_predicate(False, Outcome.FAILURE) == Predicate.UNDEFINED
    for outcome, code in OUTCOME_CODES.items():
        assert outcome_from_code(code) == outcome
    assert outcome_from_code(math.nan) is None


def test_bind_arm_picks_the_arm_that_can_reach():
    shoulders = {"left_arm": [0.0, 0.4, 1.1], "right_arm": [0.0, -0.4, 1.1]}
    assert bind_arm([0.5, 0.25, 0.8], shoulders, 0.95) == ("left_arm", True)
    assert bind_arm([0.5, -0.25, 0.8], shoulders, 0.95) == ("right_arm", True)
    arm, reachable = bind_arm([1.6, -0.1, 0.8], shoulders, 0.95)
    assert arm == "right_arm" and not reachable
    with pytest.raises(ValueError):
        bind_arm([math.nan, 0.0, 0.0], shoulders, 0.95)


def _steps(spec, observations, params=LearningParams(dwell_timeout=1.0)):
    """Greedy execution through a list of (time, observed state) with an empty learner."""
    learner = new_learner(spec, params)
    run = start_execution(spec, 1, 0.0)
    runs = []
    for t, key in observations:
        run = schema_step(spec, learner, run, key, t, params, learn=False, explore=False, seed=0)
        runs.append(run)
    return runs


def test_decisions_happen_on_state_changes_and_on_stalls_only():
    # With an empty table the greedy action is action 0 (saccade) everywhere.
    runs = _steps(SEARCHTRACK, [(0.0, "XX"), (0.04, "XX"), (0.08, "0X"), (0.5, "0X"), (3.0, "0X")])
    assert [r.decision for r in runs] == [1, 1, 2, 2, 2]  # saccade is busy (0): no stall decision
    runs = _steps(SEARCHTRACK, [(0.0, "XX"), (0.08, "1X"), (0.5, "1X"), (1.2, "1X")])
    assert [r.decision for r in runs] == [1, 2, 2, 3]  # idle (1) for the dwell timeout: re-decide


def test_execution_ends_by_rule_or_time_limit():
    params = LearningParams(time_limit=5.0, dwell_timeout=1.0)
    runs = _steps(SEARCHTRACK, [(0.0, "XX"), (0.1, "0-"), (5.0, "0-")], params)
    assert runs[-1].outcome == Outcome.UNDEFINED  # never saw the stimulus
    runs = _steps(SEARCHTRACK, [(0.0, "XX"), (0.1, "00"), (5.0, "00")], params)
    assert runs[-1].outcome == Outcome.FAILURE  # saw it, never tracked it to quiescence
    runs = _steps(SEARCHTRACK, [(0.0, "XX"), (0.1, "00"), (0.9, "01")], params)
    assert runs[-1].outcome == Outcome.SUCCESS and runs[-1].mmi_reward == 1.0
    assert runs[-1].predicate == Predicate.QUIESCENT
    assert [s.state for s in runs[-1].history] == ["XX", "00"]


def test_sub_schema_is_an_option_with_its_own_execution_number():
    learner = new_learner(REACHTOUCH)
    learner.q.values["XXX"] = np.array([1.0, 0.0, 0.0, 0.0])  # greedy: searchtrack
    learner.visits["XXX"] = np.ones(4)
    params = LearningParams()
    run = start_execution(REACHTOUCH, 7, 0.0)
    run = schema_step(REACHTOUCH, learner, run, "XXX", 0.0, params, learn=False, explore=False, seed=0)
    assert run.commands == (7001.0, 0.0, 0.0)
    # While SEARCHTRACK runs (p_st 0) nothing is decided, even after a long time.
    run2 = schema_step(REACHTOUCH, learner, run, "0XX", 10.0, params, learn=False, explore=False, seed=0)
    assert run2.decision == run.decision and run2.commands == run.commands
    stopped = stop_execution(REACHTOUCH, run2, 11.0)
    assert stopped.predicate == Predicate.UNKNOWN and stopped.commands == (0.0, 0.0, 0.0)


# --- the SchemaPolicy LeafSystem ---------------------------------------------------------------

def _policy_diagram(spec, learner=None):
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from dexter_drake.systems.schema_policy import SchemaPolicy

    builder = DiagramBuilder()
    dut = builder.AddSystem(SchemaPolicy(spec, learner))
    builder.ExportInput(dut.GetInputPort("predicates"), "predicates")
    builder.ExportInput(dut.GetInputPort("run"), "run")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    return diagram, dut, simulator


def test_policy_system_nan_inputs_read_as_unknown_and_nothing_nan_leaves():
    learner = new_learner(SEARCHTRACK)
    for state in ("XX", "0-", "00"):
        learner.q.values[state] = np.array([0.0, 0.0, 1.0])
        learner.visits[state] = np.ones(3)
    diagram, dut, simulator = _policy_diagram(SEARCHTRACK, learner)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("run").FixValue(context, [1.0])
    diagram.GetInputPort("predicates").FixValue(context, [math.nan, math.inf])
    simulator.AdvanceTo(0.5)
    sub = dut.GetMyContextFromRoot(context)
    for port in ("component_commands", "action", "predicate", "outcome", "mmi_reward"):
        assert np.all(np.isfinite(dut.GetOutputPort(port).Eval(sub)))
    assert list(dut.GetOutputPort("component_commands").Eval(sub)) == [1.0, 1.0]  # c_saccade ◁ c_track
    assert dut.GetOutputPort("predicate").Eval(sub)[0] == Predicate.TRANSIENT
    # The track quiesces: success, predicate 1, commands off.
    diagram.GetInputPort("predicates").FixValue(context, [0.0, 0.0])
    simulator.AdvanceTo(0.6)
    diagram.GetInputPort("predicates").FixValue(context, [float(p) for p in parse_state("01")])
    simulator.AdvanceTo(0.7)
    assert dut.GetOutputPort("predicate").Eval(sub)[0] == Predicate.QUIESCENT
    assert outcome_from_code(dut.GetOutputPort("outcome").Eval(sub)[0]) == Outcome.SUCCESS
    assert dut.GetOutputPort("mmi_reward").Eval(sub)[0] == 1.0
    assert list(dut.GetOutputPort("component_commands").Eval(sub)) == [0.0, 0.0]
    # run <= 0 stops it: X.
    diagram.GetInputPort("run").FixValue(context, [0.0])
    simulator.AdvanceTo(0.8)
    assert dut.GetOutputPort("predicate").Eval(sub)[0] == Predicate.UNKNOWN


def test_fig2_graphs_and_the_graph_command(tmp_path):
    from dexter_drake.app.cli import main
    from dexter_drake.schema_graph import reference_graph

    dut = reference_graph(REACHTOUCH)
    text = dut.to_string()
    for state in ("XXX", "X--", "1XX", "X0-", "X00", "X01", "X1-", "-XX"):
        assert f'"({state})"' in text
    assert "r_mmi = +1" in text and "SEARCHTRACK" in text and "c_reach ◁ c_touch" in text
    assert text.count("r_mmi = +1") == 1  # one rewarding event: the touch
    out = tmp_path / "rt.dot"
    assert main(["graph", "schema", "reachtouch", "--out", str(out)]) == 0
    learned = out.read_text()  # the shipped policy's observed greedy transitions
    assert "learned (robot, seed 0, 150 episodes; matches Fig. 2)" in learned
    assert learned.count("r_mmi = +1") == 1 and "s_Xmm -> s_1XX [label=SEARCHTRACK" in learned


def test_saccade_start_up_is_not_a_decision_state():
    # On the station c_saccade reads "-" for one control period, before it has chosen its
    # first target; its sigma (the head joints) is always measured, so that is start-up.
    runs = _steps(SEARCHTRACK, [(0.0, "XX"), (0.04, "--"), (0.08, "-X"), (0.12, "0X")])
    assert [r.decision for r in runs] == [1, 1, 1, 2]
    assert runs[-1].history[0].state == "XX" and runs[-1].history[0].next_state == "0X"


def test_approach_reference_aims_at_the_top_and_keeps_descending_when_latched():
    """REACHTOUCH's reach reference: over the ball it is the ball's top (x raised by
    the radius of the sphere of gamma_x); the latch holds the ball's position, not
    the raised reference of the moment it latched, so the hand still comes down."""
    import math

    from pydrake.systems.analysis import Simulator

    from dexter_drake import perception as P
    from dexter_drake.systems.schema_policy import ApproachReference

    x, r = np.array([0.5, 0.2, 0.79]), 0.04
    stereo = np.zeros(P.STEREO_SIZE)
    stereo[P.STEREO_FOUND], stereo[P.STEREO_X], stereo[P.STEREO_VOLUME] = 1.0, x, 4 / 3 * math.pi * r ** 3
    dut = ApproachReference(0.0, 1.0, 0.15, 0.06, top=True)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("enable").FixValue(context, [1.0])
    dut.GetInputPort("stereo").FixValue(context, stereo)

    def reference(palm_xyz):
        palm = np.zeros(12)
        palm[:3] = palm_xyz
        dut.GetInputPort("palm_pose").FixValue(context, palm)
        return dut.GetOutputPort("stereo").Eval(context)[P.STEREO_X]

    far = reference([0.5, 0.3, 1.0])  # 10 cm away: raised by 10 cm more
    np.testing.assert_allclose(far, x + [0, 0, r + 0.1], atol=1e-9)
    near = reference([0.5, 0.25, 0.9])  # within the latch
    Simulator(dut, context).AdvanceTo(0.1)  # its periodic update latches
    assert context.get_discrete_state(0).get_value()[0] == 1.0
    stereo_hidden = stereo.copy()
    stereo_hidden[P.STEREO_FOUND] = 0.0  # the hand now hides the ball
    dut.GetInputPort("stereo").FixValue(context, stereo_hidden)
    over = reference([0.5, 0.2, 0.85])  # centred over it: the reference is the top
    np.testing.assert_allclose(over, x + [0, 0, r], atol=1e-9)
    assert near[2] > over[2]
    # A surface (sphere-equivalent radius above max_radius, e.g. the table): x itself.
    np.testing.assert_allclose(dut.raised(x, x, 4 / 3 * math.pi * 0.3 ** 3), x, atol=1e-12)
    plain = ApproachReference(0.0, 1.0, 0.15, 0.06)  # top=False: the centre
    np.testing.assert_allclose(plain.raised(x, x, stereo[P.STEREO_VOLUME]), x, atol=1e-12)


def test_a_momentary_signal_loss_is_not_a_decision_and_a_lasting_one_is():
    # Track defined (00), then its blob drops for 0.2 s and returns: no decision. A loss
    # that lasts signal_loss_hold (0.5 s) is one, at the first observation after it.
    runs = _steps(SEARCHTRACK, [(0.0, "XX"), (0.1, "00"), (0.3, "0-"), (0.5, "00"),
                                (1.0, "0-"), (1.2, "0-"), (1.6, "0-")])
    assert [r.decision for r in runs] == [1, 2, 2, 2, 2, 2, 3]
    assert [s.next_state for s in runs[-1].history] == ["00", "0-"]
    assert runs[-1].history[-1].duration == pytest.approx(1.5)
    # Any other change decides at once, the loss included in it.
    runs = _steps(SEARCHTRACK, [(0.0, "XX"), (0.1, "00"), (0.3, "0-"), (0.4, "1-")])
    assert [r.decision for r in runs] == [1, 2, 2, 3]
    # signal_loss_hold 0 is the first sessions' rule: every change is a decision.
    runs = _steps(SEARCHTRACK, [(0.0, "XX"), (0.1, "00"), (0.3, "0-"), (0.5, "00")],
                  LearningParams(dwell_timeout=1.0, signal_loss_hold=0.0))
    assert [r.decision for r in runs] == [1, 2, 3, 4]


def test_reachtouch_failure_waits_for_the_contact_loss_to_last():
    from dexter_drake.schema_learning import reference_learner

    def ends(observations, hold):
        params = LearningParams(signal_loss_hold=hold)
        learner, run = reference_learner(REACHTOUCH), start_execution(REACHTOUCH, 1, 0.0)
        for t, key in observations:
            run = schema_step(REACHTOUCH, learner, run, key, t, params, learn=False, explore=False, seed=0)
            if not run.running:
                return t, run.outcome
        return None, None

    # The reach has quiesced (X10) and a fingertip contact flickers off for 0.3 s.
    flicker = [(0.0, "XXX"), (0.08, "X0-"), (1.0, "X00"), (1.5, "X10"), (2.0, "X1-"), (2.3, "X10"),
               (5.0, "X11")]
    assert ends(flicker, 0.5) == (5.0, Outcome.SUCCESS)
    assert ends(flicker, 0.0) == (2.0, Outcome.FAILURE)
    lost = [(0.0, "XXX"), (0.08, "X0-"), (1.0, "X00"), (1.5, "X10"), (2.0, "X1-"), (2.3, "X1-"),
            (2.52, "X1-")]
    assert ends(lost, 0.5) == (2.52, Outcome.FAILURE)


def test_reachtouch_learning_starts_most_episodes_looking_at_the_target():
    from dexter_drake.diagrams.schema_runs import REACHTOUCH_START_IN_VIEW, reachtouch_start_in_view

    starts = [reachtouch_start_in_view(0, episode) for episode in range(1, 201)]
    assert REACHTOUCH_START_IN_VIEW == 0.75 and 130 <= sum(starts) <= 170
    assert starts == [reachtouch_start_in_view(0, episode) for episode in range(1, 201)]
    assert starts != [reachtouch_start_in_view(1, episode) for episode in range(1, 201)]
