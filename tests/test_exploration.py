"""Model exploration programs: reward and predicates on hand-made sequences, the Q update by
hand, and the whole explorer as a Drake Diagram under a Simulator."""

import math

import numpy as np
import pytest

from dexter_drake.exploration import ExplorerConfig, explore_step, initial_explorer_state
from dexter_drake.intrinsic_reward import (AffordanceReward, RewardInput, make_reward,
                                           register_reward, reward_names)
from dexter_drake.predicate import Predicate, state_symbol
from dexter_drake.qlearning import rng_stream


def test_r_aff_on_hand_made_outcomes():
    dut = make_reward("r_aff")
    assert dut(RewardInput(0, False, True, 0.3, 7.0, 0.05)) == pytest.approx(0.25)
    assert dut(RewardInput(0, False, True, -0.3, 7.0, 0.05)) == pytest.approx(0.25)  # |change|
    assert dut(RewardInput(0, False, False, 0.9, 7.0, 0.05)) == pytest.approx(-0.05)  # failure: cost only
    assert dut(RewardInput(2, True, False, 0.0, 0.0, 0.05)) == 0.0  # NOOP is free


def test_rewards_are_pluggable_by_name():
    with pytest.raises(KeyError, match="r_aff"):
        make_reward("no-such-reward")
    register_reward("test_constant", lambda cfg: type("C", (), {"name": "c", "__call__":
                                                                lambda self, x: cfg["value"]})())
    assert "test_constant" in reward_names()
    assert make_reward("test_constant", {"value": 0.7})(RewardInput(0, False, True, 0, 0, 0)) == 0.7
    with pytest.raises(ValueError):
        make_reward("r_aff", {"unexpected": 1})


def _step(state, config, action, success, raw, count, defined=(True,), predicted=None, context_p=None):
    state = state.copy()
    state.action = action
    return explore_step(state, config, success=success, raw_change=raw, defined=defined,
                        rng=rng_stream(0, 0, state.step + 1, 1), model_count=count, predicted=predicted,
                        context_p=context_p)


def test_predicates_on_a_hand_made_sequence():
    config = ExplorerConfig(("A",), epsilon=0.0, epsilon_m=0.1, normalisation="none",
                            filter_time_constant=0.0, surprise="change")
    dut = initial_explorer_state(config)
    assert dut.state_key == "X"
    dut, rec = _step(dut, config, 0, False, math.nan, 0)  # a failure teaches nothing
    assert rec.predicates == (Predicate.UNKNOWN,) and rec.reward == pytest.approx(-0.05)
    dut, rec = _step(dut, config, 0, True, 0.0, 1)  # one sample: known, but transient
    assert rec.predicates == (Predicate.TRANSIENT,)
    dut, rec = _step(dut, config, 0, True, -0.5, 2)
    assert rec.predicates == (Predicate.TRANSIENT,) and rec.reward == pytest.approx(0.45)
    dut, rec = _step(dut, config, 0, True, 0.08, 3)
    assert rec.predicates == (Predicate.QUIESCENT,)
    assert dut.first_quiescence_execution[0] == 4 and dut.first_quiescence_step[0] == 3
    dut, rec = _step(dut, config, 1, False, math.nan, 0, defined=(False,))  # NOOP; stimulus gone
    assert rec.predicates == (Predicate.UNDEFINED,) and rec.reward == 0.0
    assert dut.state_key == "-"
    # Surprise: the perceived context would change the quiescent model a lot.
    dut, rec = _step(dut, config, 1, False, math.nan, 0, predicted=[0.5])
    assert rec.predicates == (Predicate.TRANSIENT,)
    dut, rec = _step(dut, config, 1, False, math.nan, 0, predicted=[0.05])
    assert rec.predicates == (Predicate.QUIESCENT,)


def test_filtered_quiescence_and_likelihood_surprise():
    config = ExplorerConfig(("A",), epsilon=0.0, epsilon_m=0.1, normalisation="none",
                            filter_time_constant=1.0, surprise="likelihood", surprise_alpha=1e-3)
    dut = initial_explorer_state(config)
    dut, _ = _step(dut, config, 0, True, 0.0, 1)
    # tau = 1 execution: the filtered rate moves halfway: 0.5, 0.25, 0.125, 0.0625.
    expected = [Predicate.TRANSIENT, Predicate.TRANSIENT, Predicate.TRANSIENT, Predicate.QUIESCENT]
    for k, (raw, want) in enumerate(zip([0.5, 0.0, 0.0, 0.0], expected)):
        dut, rec = _step(dut, config, 0, True, raw, k + 2)
        assert rec.predicates == (want,), k
    assert dut.first_quiescence_execution[0] == 5
    dut, rec = _step(dut, config, 1, False, math.nan, 0, context_p=[1e-4])  # the ball moved
    assert rec.predicates == (Predicate.TRANSIENT,)
    dut, rec = _step(dut, config, 1, False, math.nan, 0, context_p=[0.3])
    assert rec.predicates == (Predicate.QUIESCENT,)


def test_changes_are_normalised_to_the_running_maximum_over_models():
    config = ExplorerConfig(("A", "B"), epsilon=0.0, normalisation="running_max", q_initial=0.0)
    dut = initial_explorer_state(config)
    dut, rec = _step(dut, config, 0, True, 2.0, 2, defined=(True, True))
    assert rec.change == pytest.approx([1.0, 0.0]) and rec.reward == pytest.approx(0.95)
    dut, rec = _step(dut, config, 1, True, -0.5, 2, defined=(True, True))
    assert rec.change == pytest.approx([0.0, 0.25]) and dut.normaliser == 2.0
    dut, rec = _step(dut, config, 1, True, 4.0, 3, defined=(True, True))
    assert rec.change == pytest.approx([0.0, 1.0]) and dut.normaliser == 4.0


def test_q_update_on_a_two_state_example_by_hand():
    config = ExplorerConfig(("A",), epsilon=0.0, learning_rate=0.5, discount=0.9, normalisation="none",
                            q_initial=0.0)
    dut = initial_explorer_state(config)
    # X --A (fails: reward -0.05)--> X: Q(X,A) = 0.5 * (-0.05 + 0.9 * max(0, 0)) = -0.025.
    dut, _ = _step(dut, config, 0, False, math.nan, 0)
    assert dut.q.q("X") == pytest.approx([-0.025, 0.0])
    # X --A (succeeds, change 0.5: reward 0.45)--> 0: Q(X,A) += 0.5 * (0.45 + 0.9 * 0 + 0.025).
    dut, _ = _step(dut, config, 0, True, 0.5, 2)
    assert dut.q.q("X") == pytest.approx([-0.025 + 0.5 * 0.475, 0.0])
    # 0 --NOOP (reward 0)--> 0: Q(0,NOOP) = 0.5 * (0 + 0.9 * max Q(0)) = 0 (Q(0) still zero).
    dut, _ = _step(dut, config, 1, False, math.nan, 0)
    assert dut.q.q("0") == pytest.approx([0.0, 0.0])
    # 0 --A (change 0.3: reward 0.25)--> 0: Q(0,A) = 0.5 * (0.25 + 0.9 * 0) = 0.125.
    dut, _ = _step(dut, config, 0, True, 0.3, 3)
    assert dut.q.q("0") == pytest.approx([0.125, 0.0])
    assert dut.action == 0  # greedy (epsilon 0) picks the best action


def _small_problem():
    from dexter_drake.affordance import ModelConfig
    from dexter_drake.sampled_world import paper_calibration
    from dexter_drake.scenario import resolve_scenario

    scenario = resolve_scenario("three-objects")
    return scenario, paper_calibration(), ExplorerConfig(tuple(scenario.behaviours)), ModelConfig()


def test_the_explorer_runs_as_a_diagram_under_a_simulator():
    from pydrake.systems.analysis import Simulator

    from dexter_drake.diagrams.sampled_exploration import build_sampled_exploration, run_trial

    scenario, cal, config, model_config = _small_problem()
    built = build_sampled_exploration(scenario, cal, config, model_config, seed=3, trial=1)
    dut = Simulator(built.diagram)
    dut.AdvanceTo(20.0)
    context = dut.get_context()
    explorer_context = built.explorer.GetMyContextFromRoot(context)
    program = built.explorer.program(explorer_context)
    assert program.step == 20 and program.executions.sum() == 20
    request = built.explorer.GetOutputPort("action_request").Eval(explorer_context)
    assert request[0] == 20 and 0 <= request[1] <= len(config.actions)
    # No NaN leaves a system; memories expose their models on ports.
    for memory in built.memories:
        mc = memory.GetMyContextFromRoot(context)
        for name in ("mean", "covariance", "variance_magnitude", "variance_change", "predicate", "report"):
            assert np.all(np.isfinite(memory.GetOutputPort(name).Eval(mc))), name
        model = memory.memory(mc).model
        np.testing.assert_allclose(memory.GetOutputPort("covariance").Eval(mc),
                                   model.covariance().reshape(-1))
    preds = built.explorer.GetOutputPort("predicates").Eval(explorer_context)
    assert state_symbol(preds) == program.state_key
    # Same seed, same trial: the same trial, bit for bit; the plain loop agrees.
    a = run_trial(scenario, cal, config, model_config, seed=3, trial=1, actions=30)
    b = run_trial(scenario, cal, config, model_config, seed=3, trial=1, actions=30)
    np.testing.assert_array_equal(a.action, b.action)
    np.testing.assert_array_equal(a.reward, b.reward)
    from dexter_drake.exploration_loop import run_trial_plain

    plain = run_trial_plain(scenario, cal, config, model_config, 3, 1, 30)
    np.testing.assert_array_equal(a.action, plain["action"])
    np.testing.assert_array_equal(a.reward, plain["reward"])
    c = run_trial(scenario, cal, config, model_config, seed=4, trial=1, actions=30)
    assert not np.array_equal(a.action, c.action)


def test_a_reused_diagram_runs_each_trial_as_one_built_for_it():
    """run_trial keeps one Diagram per settings and makes a fresh Context the start of each
    trial (`set_trial`); after running another trial on it, a trial's records equal those of
    a Diagram built with that seed and trial, run from its default Context."""
    from pydrake.systems.analysis import Simulator

    from dexter_drake.diagrams.sampled_exploration import build_sampled_exploration, run_trial, trial_diagram
    from dexter_drake.systems.sampled_world import EXPLORER_OFFSET

    scenario, cal, config, model_config = _small_problem()
    run_trial(scenario, cal, config, model_config, seed=9, trial=5, actions=12)
    reused = run_trial(scenario, cal, config, model_config, seed=3, trial=1, actions=12)
    assert trial_diagram(scenario, cal, config, model_config) is trial_diagram(scenario, cal, config, model_config)
    built = build_sampled_exploration(scenario, cal, config, model_config, seed=3, trial=1)
    simulator = Simulator(built.diagram)
    explorer_context = built.explorer.GetMyContextFromRoot(simulator.get_context())
    records = []
    for k in range(12):
        simulator.AdvanceTo(k + EXPLORER_OFFSET + 0.125)
        records.append(built.explorer.record(explorer_context))
    assert reused.action.tolist() == [r.action for r in records]
    assert reused.reward.tolist() == [r.reward for r in records]
    np.testing.assert_array_equal(reused.change, np.array([r.change for r in records]))
    other = run_trial(scenario, cal, config, model_config, seed=9, trial=5, actions=12)
    assert other.action.tolist() != reused.action.tolist() or other.reward.tolist() != reused.reward.tolist()


def test_diagram_graph_shows_the_port_contract():
    from dexter_drake.diagrams.sampled_exploration import build_sampled_exploration

    scenario, cal, config, model_config = _small_problem()
    dut = build_sampled_exploration(scenario, cal, config, model_config, 0, 0).diagram
    text = dut.GetGraphvizString()
    for port in ("action_request", "action_outcome", "report", "quiescence_0", "quiescence"):
        assert port in text


def test_one_set_of_exploration_defaults():
    """ExplorerConfig's defaults are the scenario's `exploration:` block's, field by field."""
    import dataclasses

    from dexter_drake.app.run_config import explorer_config
    from dexter_drake.scenario import Exploration, resolve_scenario

    config = ExplorerConfig(("A",))
    shared = [f.name for f in dataclasses.fields(Exploration) if hasattr(config, f.name)]
    assert len(shared) >= 12
    for name in shared:
        mine, theirs = getattr(config, name), getattr(Exploration(), name)
        if isinstance(theirs, dict):  # reward_options: the scenario's mapping, as sorted pairs
            theirs = tuple(sorted(theirs.items()))
        assert mine == theirs, name
    scenario = resolve_scenario("table")
    from_scenario, model = explorer_config(scenario)
    assert from_scenario == dataclasses.replace(config, actions=from_scenario.actions)
    from dexter_drake.affordance import ModelConfig

    assert (ModelConfig().prior, ModelConfig().magnitude) == (model.prior, model.magnitude)


def test_per_model_normalisation_by_hand():
    """Each model's change over its own largest change: B's small changes stay large for B."""
    config = ExplorerConfig(("A", "B"), epsilon=0.0, normalisation="per_model", filter_time_constant=0.0)
    dut = initial_explorer_state(config)
    dut, rec = _step(dut, config, 0, True, 8.0, 2, defined=(True, True))
    assert rec.change == pytest.approx([1.0, 0.0])
    dut, rec = _step(dut, config, 1, True, 0.4, 2, defined=(True, True))
    assert rec.change == pytest.approx([0.0, 1.0])  # running_max would give 0.05: quiescent
    dut, rec = _step(dut, config, 1, True, 0.2, 3, defined=(True, True))
    assert rec.change == pytest.approx([0.0, 0.5]) and rec.predicates[1] == Predicate.TRANSIENT
    dut, rec = _step(dut, config, 1, True, 0.02, 4, defined=(True, True))
    assert rec.change == pytest.approx([0.0, 0.05]) and rec.predicates[1] == Predicate.QUIESCENT
    assert list(dut.model_normaliser) == [8.0, 0.4] and dut.normaliser == 8.0


def test_log_trace_magnitude_is_the_relative_change():
    from dexter_drake.affordance import GaussianAffordanceModel, ModelConfig

    dut = GaussianAffordanceModel(2, ModelConfig(magnitude="log_trace"))
    ref = GaussianAffordanceModel(2, ModelConfig(magnitude="trace"))
    rng = np.random.default_rng(0)
    for x in rng.normal(0, 3, (6, 2)):
        before = ref.magnitude
        ref.update(x)
        assert dut.update(x) == pytest.approx(math.log(ref.magnitude / before))
