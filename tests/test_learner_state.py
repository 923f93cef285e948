"""The learners as numeric discrete state: fixed layouts, logged learning, replay from a saved Context.

The explorer's program, the affordance memories' models and the schema
policies' Q tables live in Drake discrete state with layouts defined in the
library (`exploration.program_layout`, `affordance.memory_layout`,
`schema_learning.learner_layout` / `run_layout`); these tests check the
round trips bit for bit, read the learning back from a `VectorLogSink` on each
learner's state output port, and replay the rest of a trial from a copy of the
Context taken mid-trial.
"""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from dexter_drake.affordance import (GaussianAffordanceModel, MemoryState, ModelConfig,
                                     memory_from_vector, memory_layout, memory_to_vector)
from dexter_drake.diagrams.sampled_exploration import build_sampled_exploration
from dexter_drake.diagrams.schema_runs import SchemaExecutor
from dexter_drake.exploration import (ExplorerConfig, explore_step, first_action, program_from_vector,
                                      program_layout, program_to_vector, record_from_vector,
                                      record_to_vector)
from dexter_drake.predicate import Predicate, predicate_of
from dexter_drake.qlearning import rng_stream, state_index, state_of_index
from dexter_drake.sampled_world import paper_calibration
from dexter_drake.scenario import resolve_scenario
from dexter_drake.schema import REACHTOUCH, SEARCHTRACK
from dexter_drake.schema_learning import (LearningParams, learn_on_model, learner_from_vector,
                                          learner_layout, learner_to_vector, run_from_vector,
                                          run_on_model, run_to_vector)
from dexter_drake.state_layout import StateLayout
from dexter_drake.systems.sampled_world import EXPLORER_OFFSET
from schema_doubles import ReachTouchWorldDouble, SearchTrackWorldDouble, learning_on_a_double


def _problem(**explorer):
    scenario = resolve_scenario("three-objects")
    return scenario, paper_calibration(), ExplorerConfig(tuple(scenario.behaviours), **explorer), ModelConfig()


def _tick(step: int, period: float = 1.0) -> float:
    """A time just after the explorer's decision of step `step`."""
    return step * period + EXPLORER_OFFSET + 0.125 * period


# -- layouts -----------------------------------------------------------------

def test_layout_blocks_names_and_namedview():
    dut = StateLayout("Demo", (("count", ()), ("mean", (2,)), ("scatter", (2, 2))))
    assert dut.size == 7
    assert dut.element_names() == ("count", "mean_0", "mean_1", "scatter_0_0", "scatter_0_1",
                                   "scatter_1_0", "scatter_1_1")
    v = dut.pack({"count": 3, "mean": [1.0, 2.0], "scatter": [[4.0, 5.0], [6.0, 7.0]]})
    np.testing.assert_array_equal(v, [3, 1, 2, 4, 5, 6, 7])
    assert dut.get(v, "scatter")[1, 0] == 6.0
    view = dut.namedview()(v)
    assert view.scatter_0_1 == 5.0 and view.count == 3.0
    with pytest.raises(KeyError, match="mean"):
        dut.pack({"count": 1})
    with pytest.raises(ValueError, match="declared twice"):
        StateLayout("Bad", (("a", ()), ("a", (2,))))
    for i in (0, 5, 63):
        assert state_index(state_of_index(i, 3)) == i
    assert state_index("XXX") == 0 and state_index("111") == 63 and state_index("0-") == 9


def test_memory_round_trip_is_bit_exact_and_keeps_no_nan():
    model = GaussianAffordanceModel(3, ModelConfig(feature_scale=(0.1, 0.2, 0.3)))
    fresh = memory_to_vector(MemoryState(model.copy()))
    assert np.all(np.isfinite(fresh))  # NaN change and NaN predictions are flags, not NaNs
    back = memory_from_vector(fresh, 3, model.config)
    assert math.isnan(back.model.change) and math.isnan(back.predicted_change) and back.outcome_id == -1
    rng = np.random.default_rng(1)
    for _ in range(5):
        model.update(rng.normal(size=3) * 0.1)
    model.rejected_updates = 2
    memory = MemoryState(model, 7, True, False, model.predicted_change([0.01, 0.02, 0.0]), 0.25)
    v = memory_to_vector(memory)
    assert v.shape == (memory_layout(3).size,)
    back = memory_from_vector(v, 3, model.config)
    assert back.model.count == 5 and back.outcome_id == 7 and back.updated and not back.defined
    np.testing.assert_array_equal(back.model.data_mean, model.data_mean)
    np.testing.assert_array_equal(back.model.scatter, model.scatter)
    assert (back.model.magnitude, back.model.change) == (model.magnitude, model.change)
    assert back.model.rejected_updates == 2
    assert (back.predicted_change, back.context_p) == (memory.predicted_change, 0.25)
    np.testing.assert_array_equal(memory_to_vector(back), v)


def test_program_and_learner_round_trips_are_bit_exact():
    config = ExplorerConfig(("A", "B", "C"), epsilon=0.3, filter_time_constant=1.0)
    program = first_action(config, rng_stream(0, 0, 0, 1))
    record = None
    rng = np.random.default_rng(2)
    for step in range(25):
        a = program.action
        program, record = explore_step(program, config, success=bool(rng.random() < 0.7),
                                       raw_change=float(rng.normal()), defined=[True, True, step % 5 > 0],
                                       rng=rng_stream(0, 0, step + 1, 1), model_count=step // 3 + a)
    back = program_from_vector(program_to_vector(program, config), config)
    assert len(program.q.values) >= 2
    assert {k: list(v) for k, v in back.q.values.items()} == {k: list(v) for k, v in program.q.values.items()}
    for name in ("normaliser", "step", "state_key", "action", "reward_scale", "errors"):
        assert getattr(back, name) == getattr(program, name), name
    for name in ("detectors", "executions", "first_quiescence_execution", "first_quiescence_step",
                 "last_quiescence_execution", "model_normaliser"):
        np.testing.assert_array_equal(getattr(back, name), getattr(program, name))
    assert back.executions.dtype == np.int64
    rec = record_from_vector(record_to_vector(record, 3), 3)
    assert rec.step == record.step and rec.reward == record.reward and rec.predicates == record.predicates
    np.testing.assert_array_equal(rec.change, record.change)
    assert record_from_vector(record_to_vector(None, 3), 3) is None
    assert program_layout(config).size == 1 + 64 + 64 * 4 + 3 * 5 + 1 + 1 + 3 + 1 + 4 + 3 * 3 + 1 + 3
    # The factored Q form: one row per (model, predicate), 4n rows instead of 4^n.
    factored = dataclasses.replace(config, q_form="factored")
    program = first_action(factored, rng_stream(0, 0, 0, 1))
    for step in range(10):
        program, _ = explore_step(program, factored, success=True, raw_change=0.5 / (step + 1),
                                  defined=[True] * 3, rng=rng_stream(0, 0, step + 1, 1), model_count=step)
    back = program_from_vector(program_to_vector(program, factored), factored)
    assert any(":" in k for k in program.q.values)
    assert {k: list(v) for k, v in back.q.values.items()} == {k: list(v) for k, v in program.q.values.items()}
    assert program_layout(factored).size == program_layout(config).size - (64 - 12) * 5

    learned = learn_on_model(REACHTOUCH, ReachTouchWorldDouble(), 30, seed=1).learner
    v = learner_to_vector(learned, REACHTOUCH)
    assert v.shape == (learner_layout(REACHTOUCH).size,)
    back = learner_from_vector(v, REACHTOUCH)
    assert back.q.to_json() == learned.q.to_json()
    assert {k: list(r) for k, r in back.visits.items()} == {k: list(r) for k, r in learned.visits.items()}
    assert back.policy(REACHTOUCH) == learned.policy(REACHTOUCH)
    run, history = run_on_model(REACHTOUCH, ReachTouchWorldDouble(), learned, 3, 1, LearningParams(),
                                learn=False, explore=False)
    assert history and run.last is not None
    again = run_from_vector(run_to_vector(run, REACHTOUCH), REACHTOUCH, run.history)
    assert again == run


# -- logged learning -----------------------------------------------------------

def test_a_vector_log_sink_records_the_learning_of_a_sampled_trial():
    scenario, cal, config, model_config = _problem()
    built = build_sampled_exploration(scenario, cal, config, model_config, seed=5, trial=2,
                                      log_learners=True)
    explorer, memories = built.explorer, built.memories
    program_log = built.loggers["explorer"]
    memory_logs = [built.loggers[m.get_name()] for m in memories]
    simulator = Simulator(built.diagram)
    context = simulator.get_context()
    records = []
    steps = 15
    for k in range(steps):
        simulator.AdvanceTo(_tick(k))
        records.append(explorer.record(explorer.GetMyContextFromRoot(context)))
    simulator.AdvanceTo(float(steps))  # one more logging sample, at t = steps
    log = program_log.FindLog(context)
    times = log.sample_times()
    np.testing.assert_array_equal(times, np.arange(steps + 1, dtype=float))
    layout = explorer.program_layout
    data = log.data()  # (size, samples)
    assert data.shape == (layout.size, steps + 1)
    # Sample k is the program after k decisions: its step, its executions and its Q table.
    np.testing.assert_array_equal(data[layout.slice("step")].ravel(), np.arange(steps + 1))
    for k in range(1, steps + 1):
        executed = np.bincount([r.action for r in records[:k]], minlength=len(config.actions) + 1)
        np.testing.assert_array_equal(data[layout.slice("executions"), k], executed)
    q = data[layout.slice("q")]
    assert not np.array_equal(q[:, 1], q[:, -1])  # the Q table was learned on the way
    final = explorer.program(explorer.GetMyContextFromRoot(context))
    np.testing.assert_array_equal(data[:, -1], program_to_vector(final, config))
    # Each memory's count grows by one exactly at its action's successes.
    for i, (memory, mlog) in enumerate(zip(memories, memory_logs)):
        count = mlog.FindLog(context).data()[memory.layout.slice("count")].ravel()
        expected = [sum(1 for r in records[:k] if r.action == i and r.success) for k in range(steps + 1)]
        np.testing.assert_array_equal(count, expected)
    assert sum(r.success for r in records) >= 3


# -- replay from a saved Context ----------------------------------------------

def _learner_vectors(built, context):
    out = [built.explorer.GetOutputPort("program_state").Eval(built.explorer.GetMyContextFromRoot(context))]
    out += [m.GetOutputPort("memory_state").Eval(m.GetMyContextFromRoot(context)) for m in built.memories]
    return out


def _continue(built, simulator, start: int, stop: int):
    records = []
    for k in range(start, stop):
        simulator.AdvanceTo(_tick(k))
        records.append(built.explorer.record(built.explorer.GetMyContextFromRoot(simulator.get_context())))
    return records


def test_a_saved_context_replays_the_rest_of_a_trial_bit_for_bit():
    scenario, cal, config, model_config = _problem(filter_time_constant=1.0)
    built = build_sampled_exploration(scenario, cal, config, model_config, seed=1, trial=4)
    simulator = Simulator(built.diagram)
    _continue(built, simulator, 0, 12)
    saved = simulator.get_context().Clone()
    rest = _continue(built, simulator, 12, 30)
    end = _learner_vectors(built, simulator.get_context())

    replay = Simulator(built.diagram, saved.Clone())  # a Simulator owns and advances its Context
    replayed = _continue(built, replay, 12, 30)
    for a, b in zip(end, _learner_vectors(built, replay.get_context())):
        np.testing.assert_array_equal(a, b)
    assert [(r.action, r.reward, r.predicates) for r in rest] == \
        [(r.action, r.reward, r.predicates) for r in replayed]

    # The learners' discrete state copied into a fresh Context (beside the world's last
    # outcome, its only abstract state) replays it too; without it, it does not.
    def fresh_context(with_learners: bool):
        fresh = built.diagram.CreateDefaultContext()
        fresh.SetTime(saved.get_time())
        fresh.get_mutable_state().get_mutable_abstract_state().SetFrom(
            saved.get_state().get_abstract_state())
        if with_learners:
            fresh.get_mutable_state().get_mutable_discrete_state().SetFrom(
                saved.get_state().get_discrete_state())
        return fresh

    again = Simulator(built.diagram, fresh_context(True))
    assert [r.action for r in _continue(built, again, 12, 30)] == [r.action for r in rest]
    for a, b in zip(end, _learner_vectors(built, again.get_context())):
        np.testing.assert_array_equal(a, b)
    other = Simulator(built.diagram, fresh_context(False))
    _continue(built, other, 12, 30)
    assert not np.array_equal(end[0], _learner_vectors(built, other.get_context())[0])


def test_schema_learning_is_logged_and_a_saved_context_replays_it():
    simulator, dut, executor, log = learning_on_a_double(SEARCHTRACK, SearchTrackWorldDouble(), 3,
                                                         log_learner=True)
    diagram = simulator.get_system()
    first = [executor.run("SEARCHTRACK(green)") for _ in range(6)]
    saved = simulator.get_context().Clone()
    rest = [executor.run("SEARCHTRACK(green)") for _ in range(6)]
    context = simulator.get_context()
    learned = dut.GetOutputPort("learner").Eval(dut.GetMyContextFromRoot(context))
    # The log records the learning: the visits it holds at the end count every backup made.
    layout = dut.learner_layout
    data = log.FindLog(context).data()
    transitions = sum(len(r.transitions) for r in first + rest)
    assert transitions > 12
    assert data[layout.slice("visits")][:, 0].sum() == 0.0
    assert data[layout.slice("visits")][:, -1].sum() <= transitions
    assert learned[layout.slice("visits")].sum() == transitions
    assert all(r.transitions for r in first + rest)
    # A copy of the Context taken between executions replays the next six bit for bit.
    replay = Simulator(diagram, saved.Clone())
    replay_executor = SchemaExecutor(replay, dut, diagram.GetInputPort("run"))
    again = [replay_executor.run("SEARCHTRACK(green)") for _ in range(6)]
    assert [(r.episode, r.outcome, r.mmi_reward, r.transitions) for r in again] == \
        [(r.episode, r.outcome, r.mmi_reward, r.transitions) for r in rest]
    np.testing.assert_array_equal(
        dut.GetOutputPort("learner").Eval(dut.GetMyContextFromRoot(replay.get_context())), learned)


# -- the memory's predicate is the program's one detector ---------------------

def _old_unfiltered_reading(memory: MemoryState, scale: float, epsilon_m: float, min_samples: int) -> int:
    """What the memory's predicate port said before it read the program's detector."""
    m = memory.model
    if m.count == 0:
        return Predicate.UNKNOWN
    if not memory.defined:
        return Predicate.UNDEFINED
    if m.count < min_samples or not math.isfinite(m.change):
        return Predicate.TRANSIENT
    return Predicate.QUIESCENT if abs(m.change) / scale <= epsilon_m else Predicate.TRANSIENT


def test_the_memory_predicate_is_the_programs_filtered_detector():
    # surprise "none": the program's predicates are then its detectors' (and "-").
    scenario, cal, config, model_config = _problem(filter_time_constant=1.0, surprise="none")
    built = build_sampled_exploration(scenario, cal, config, model_config, seed=0, trial=0)
    simulator = Simulator(built.diagram)
    context = simulator.get_context()
    ec = built.explorer.GetMyContextFromRoot(context)
    disagreements = 0
    for k in range(60):
        simulator.AdvanceTo(_tick(k))
        program = built.explorer.GetOutputPort("predicates").Eval(ec)
        scale = float(built.explorer.GetOutputPort("normaliser").Eval(ec)[0])
        for i, memory in enumerate(built.memories):
            mc = memory.GetMyContextFromRoot(context)
            port = memory.GetOutputPort("predicate").Eval(mc)[0]
            detector = built.explorer.GetOutputPort(f"quiescence_{i}").Eval(ec)
            assert port == program[i], (k, i)
            if program[i] not in (Predicate.UNKNOWN, Predicate.UNDEFINED):
                assert port == predicate_of(detector)
            old = _old_unfiltered_reading(memory.memory(mc), scale, config.epsilon_m, config.min_samples)
            disagreements += int(old != port)
    assert disagreements > 0  # the unfiltered reading of the change would fail this test
