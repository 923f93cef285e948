"""Q-learning with the MMI over predicate states, against predicate-level test doubles.

The doubles (tests/schema_doubles.py) are not the robot: they test the learner.
Learning on the simulated station is in tests/test_schema_sim.py.
"""

import numpy as np
import pytest

from dexter_drake.schema import REACHTOUCH, SEARCHTRACK, Outcome, matches_reference, policy_agreement
from dexter_drake.schema_learning import (LearningParams, TransitionModel, learn_on_model,
                                          plot_learning_curve)
from schema_doubles import ReachTouchWorldDouble, SearchTrackWorldDouble, learning_on_a_double

EPISODES = 150


@pytest.mark.parametrize("spec, make_world", [
    (SEARCHTRACK, lambda: SearchTrackWorldDouble(p_visible=0.5)),
    (REACHTOUCH, lambda: ReachTouchWorldDouble(p_visible=0.75, p_reachable=0.8)),
], ids=["searchtrack", "reachtouch"])
def test_learning_from_scratch_recovers_fig2_in_8_of_10_seeds(spec, make_world):
    recovered = 0
    for seed in range(10):
        dut = learn_on_model(spec, make_world(), EPISODES, seed)
        recovered += matches_reference(spec, dut.learner.policy(spec))
        # Learning shortens the program: fewer decisions per execution late than early.
        assert np.mean(dut.decisions[-30:]) < np.mean(dut.decisions[:30])
    assert recovered >= 8


def test_learning_is_reproducible_bit_for_bit():
    a = learn_on_model(REACHTOUCH, ReachTouchWorldDouble(), 40, seed=5)
    b = learn_on_model(REACHTOUCH, ReachTouchWorldDouble(), 40, seed=5)
    c = learn_on_model(REACHTOUCH, ReachTouchWorldDouble(), 40, seed=6)
    assert a.learner.q.to_json() == b.learner.q.to_json()
    assert a.curve == b.curve
    assert a.learner.q.to_json() != c.learner.q.to_json()


def test_recorded_transition_model_relearns_the_policy():
    # "recorded" mode: learn on the empirical transitions of earlier executions.
    source = learn_on_model(REACHTOUCH, ReachTouchWorldDouble(p_visible=0.75), EPISODES, seed=1)
    model = TransitionModel.from_transitions(REACHTOUCH, source.transitions)
    again = TransitionModel.from_json(REACHTOUCH, model.to_json(REACHTOUCH))
    assert again.counts == model.counts
    recovered = sum(matches_reference(REACHTOUCH, learn_on_model(REACHTOUCH, model, EPISODES, s)
                                      .learner.policy(REACHTOUCH)) for s in range(10))
    assert recovered >= 8


def test_learning_in_drake_events_on_a_live_simulator(tmp_path):
    def learn(seed, episodes):
        simulator, dut, executor, _ = learning_on_a_double(SEARCHTRACK, SearchTrackWorldDouble(), seed)
        results = [executor.run("SEARCHTRACK(green)") for _ in range(episodes)]
        return dut.learner(dut.GetMyContextFromRoot(simulator.get_context())), results

    learner, results = learn(seed=2, episodes=120)
    agreement = policy_agreement(SEARCHTRACK, learner.policy(SEARCHTRACK))
    assert sum(agreement.values()) >= 2, agreement
    assert [r.episode for r in results] == list(range(1, 121))
    assert all(r.outcome in (Outcome.SUCCESS, Outcome.FAILURE, Outcome.UNDEFINED) for r in results)
    late = [r.mmi_reward for r in results[-30:]]
    assert np.mean(late) > 0.8
    # Reproducible: the same seed gives the same Q table, bit for bit.
    learner2, _ = learn(seed=2, episodes=20)
    learner3, _ = learn(seed=2, episodes=20)
    assert learner2.q.to_json() == learner3.q.to_json()
    plot = tmp_path / "curve.png"
    plot_learning_curve({"SEARCHTRACK(green)": [r.mmi_reward for r in results]}, plot)
    assert plot.stat().st_size > 1000


@pytest.mark.parametrize("schema", ["SEARCHTRACK"])
def test_recorded_robot_transitions_relearn_fig2_in_8_of_10_seeds(schema, tmp_path):
    """The `recorded` mode of learn-schema: Q-learning with the MMI from scratch on the
    predicate transitions recorded while the shipped policy was learned on the station."""
    from dexter_drake.app.cli import main
    from dexter_drake.policy_io import load_policy, load_shipped_policy

    shipped = load_shipped_policy(schema)
    assert shipped.mode == "robot" and shipped.recorded
    spec = shipped.spec
    model = TransitionModel.from_json(spec, shipped.recorded)
    recovered = 0
    for seed in range(10):
        dut = learn_on_model(spec, model, EPISODES, seed)
        recovered += matches_reference(spec, dut.learner.policy(spec))
    assert recovered >= 8
    # The same through the CLI, with the learning curve written as a plot.
    out = tmp_path / "relearned.json"
    assert main(["learn-schema", schema.lower(), "--colour", shipped.colour, "--mode", "recorded",
                 "--episodes", str(EPISODES), "--seed", "3", "--out", str(out)]) == 0
    again = load_policy(out, expect_schema=schema)
    assert again.mode == "recorded" and len(again.curve) == EPISODES
    assert out.with_suffix(".png").stat().st_size > 1000


def test_model_values_of_recorded_transitions_give_fig2_on_the_double():
    """Value iteration on the empirical transitions: what the data favour, without sampling noise."""
    from dexter_drake.schema_learning import model_values

    learned = learn_on_model(REACHTOUCH, ReachTouchWorldDouble(p_visible=0.75, p_reachable=0.8), EPISODES, 0)
    model = TransitionModel.from_transitions(REACHTOUCH, learned.transitions)
    q = model_values(REACHTOUCH, model)
    best = {s: REACHTOUCH.actions[int(np.nanargmax(row))].name for s, row in q.items()}
    assert matches_reference(REACHTOUCH, best), best
    # (X00) -> (X01) is the reward in one step; (X0-) is one decision further.
    assert q["X00"][REACHTOUCH.action_index("reach◁touch")] == pytest.approx(1.0)
    assert np.nanmax(q["X0-"]) == pytest.approx(0.8 * 0.7 * 1.0, abs=0.1)
    # With no discount every route that gets there is as good: the discount orders them.
    flat = model_values(REACHTOUCH, model, LearningParams(discount=0.999))
    assert np.nanmax(flat["X--"]) - np.nanmin(flat["X--"]) < np.nanmax(q["X--"]) - np.nanmin(q["X--"])
