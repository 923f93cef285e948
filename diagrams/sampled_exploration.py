"""Wiring of a model exploration program against the sampled world, and one trial run.

    world.action_outcome --> memory_i.action_outcome, explorer.action_outcome
    memory_i.report ------> explorer.model_report_i
    explorer.quiescence_i --> memory_i.quiescence
    explorer.action_request --> world.action_request

Every learner lives in the Diagram's Context; `run_trial` advances a Drake
Simulator through `actions` action periods and reads each step's record from
the explorer's state in the simulator's monitor. Two event times an action: the
memories learn at offset 0 from the world's answer to the pending request (the
world's output, computed from the request and cached by Drake until it changes; an
agent's world answers in an unrestricted update at offset 0, applied first), the
explorer decides at 0.5. The Diagram of a run's
settings is built once (`trial_diagram`); the random streams' seed and trial are
the world's and the explorer's numeric parameters, set per trial (`set_trial`).
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from dexter_drake.affordance import GaussianAffordanceModel, ModelConfig
from dexter_drake.exploration import ExplorerConfig, record_from_vector
from dexter_drake.sampled_world import Calibration, SampledWorld
from dexter_drake.scenario import Scenario
from dexter_drake.step_columns import StepColumns
from dexter_drake.systems.affordance_memory import AffordanceMemory
from dexter_drake.systems.explorer import ModelExplorer
from dexter_drake.systems.sampled_world import EXPLORER_OFFSET, WORLD_OFFSET, SampledWorldSystem


@dataclasses.dataclass
class ExplorationDiagram:
    """A built exploration diagram and handles to its parts."""

    diagram: Diagram
    world: SampledWorldSystem
    memories: list[AffordanceMemory]
    explorer: ModelExplorer
    period: float
    loggers: dict[str, VectorLogSink] = dataclasses.field(default_factory=dict)


def build_sampled_exploration(scenario: Scenario, calibration: Calibration, config: ExplorerConfig,
                              model_config: ModelConfig, seed: int, trial: int,
                              period: float = 1.0,
                              models: list[GaussianAffordanceModel] | None = None,
                              log_learners: bool = False,
                              agent_action: bool = False) -> ExplorationDiagram:
    """Builds world + one memory per behaviour + explorer.

    Args:
        scenario: the scene (objects) and behaviours.
        calibration: the sampled world's likelihoods and noise.
        config: the exploration program (its `actions` are the behaviours).
        model_config: prior and magnitude of the Gaussian models (each
            model's feature scale comes from the calibration).
        seed, trial: random-stream keys.
        period: seconds per action.
        models: initial models (e.g. a loaded memory); default: fresh priors.
        log_learners: add a VectorLogSink, sampled once per action period, on
            the explorer's `program_state` ("explorer") and each memory's
            `memory_state` (its system name): the learning, recorded.
        agent_action: the actions come from the diagram's `agent_action` input
            (an outside agent's), not the explorer's choice (systems/explorer.py).
    """
    builder = DiagramBuilder()
    world_model = SampledWorld(scenario, calibration, config.actions)
    # The program's own requests each name an action: the world answers them in its output port,
    # no event of its own (an agent's may name none: the world polled, `SampledWorldSystem`).
    world = builder.AddNamedSystem("sampled_world", SampledWorldSystem(world_model, seed, trial, period,
                                                                      polled=agent_action))
    explorer = builder.AddNamedSystem("explorer", ModelExplorer(config, seed, trial, period,
                                                               agent_action=agent_action))
    if agent_action:
        builder.ExportInput(explorer.GetInputPort("agent_action"), "agent_action")
    memories = []
    for i, name in enumerate(config.actions):
        if models is not None:
            model = models[i]
        else:
            model = GaussianAffordanceModel(world_model.feature_dim(i), dataclasses.replace(
                model_config, feature_scale=world_model.model_scale(i)))
        # The memories poll at the world's offset (after an agent's world's unrestricted update;
        # `AffordanceMemory`'s `offset`): two event times an action, the explorer's after them.
        memory = builder.AddNamedSystem(f"memory_{name}", AffordanceMemory(
            i, model, period, config.surprise, offset=WORLD_OFFSET))
        builder.Connect(world.get_output_port(), memory.GetInputPort("action_outcome"))
        builder.Connect(memory.GetOutputPort("report"), explorer.model_report_port(i))
        if explorer.model_port(i) is not None:  # a reward family that reads models
            builder.Connect(memory.GetOutputPort("model"), explorer.model_port(i))
        builder.Connect(explorer.GetOutputPort(f"quiescence_{i}"), memory.GetInputPort("quiescence"))
        memories.append(memory)
    builder.Connect(world.get_output_port(), explorer.GetInputPort("action_outcome"))
    builder.Connect(explorer.GetOutputPort("action_request"), world.GetInputPort("action_request"))
    loggers = {}
    if log_learners:
        loggers["explorer"] = LogVectorOutput(explorer.GetOutputPort("program_state"), builder, period)
        for memory in memories:
            loggers[memory.get_name()] = LogVectorOutput(memory.GetOutputPort("memory_state"), builder,
                                                         period)
    diagram = builder.Build()
    diagram.set_name(f"exploration_{scenario.name}")
    return ExplorationDiagram(diagram, world, memories, explorer, period, loggers)


@dataclasses.dataclass
class TrialResult:
    """Per-step arrays of one trial (the five per-step fields are `step_columns.ColumnFile`s
    when the trial streamed them to disk: `run_trial`'s `columns_folder`).

    Attributes:
        action: (steps,) action index per step.
        success: (steps,) MMI success per step.
        reward: (steps,) intrinsic reward per step.
        change: (steps, n) normalised |Sigma-dot| per model per step.
        predicates: (steps, n) predicate state after each step.
        first_quiescence_execution: (n,) executions before first quiescence (-1: never).
        first_quiescence_step: (n,) step index of first quiescence (-1: never).
        settled_quiescence_execution: (n,) executions at the last transition to
            quiescence, for models quiescent at the end (-1: not settled).
        executions: (n + 1,) executions per action, NOOP last.
        models: the final affordance models.
    """

    action: np.ndarray
    success: np.ndarray
    reward: np.ndarray
    change: np.ndarray
    predicates: np.ndarray
    first_quiescence_execution: np.ndarray
    first_quiescence_step: np.ndarray
    settled_quiescence_execution: np.ndarray
    executions: np.ndarray
    models: list[GaussianAffordanceModel]

def trial_result(built, context, explorer_context, records) -> TrialResult:
    """Collects a finished trial's per-step records and the explorer's and memories' state.

    Shared by the sampled and the physics exploration diagrams; `built` is either
    diagram's handle with `explorer` and `memories`; `records` a `StepColumns`
    or a list of StepRecords.
    """
    program = built.explorer.program(explorer_context)
    models = [m.memory(m.GetMyContextFromRoot(context)).model for m in built.memories]
    if not isinstance(records, StepColumns):
        columns = StepColumns(len(records), len(built.memories))
        for r in records:
            columns.append(r)
        records = columns
    return TrialResult(
        **records.arrays(),
        first_quiescence_execution=program.first_quiescence_execution.copy(),
        first_quiescence_step=program.first_quiescence_step.copy(),
        settled_quiescence_execution=np.where([p == 1 for p in program.predicates()],
                                              program.last_quiescence_execution, -1),
        executions=program.executions.copy(),
        models=[m.copy() for m in models])


def run_trial(scenario: Scenario, calibration: Calibration, config: ExplorerConfig,
              model_config: ModelConfig, seed: int, trial: int, actions: int,
              on_action=None, columns_folder: str | None = None, chunk_rows: int | None = None) -> TrialResult:
    """Simulates one trial of `actions` actions with a Drake Simulator.

    The Diagram is built once per (scenario, calibration, config, model_config) and reused
    (`trial_diagram`); each trial runs in a fresh Context made the start of (seed, trial) by the
    world's and the explorer's `set_trial`.
    `on_action`, if given, is called with (step, StepRecord) after each step (progress).
    `columns_folder`: stream the per-step columns to files there, `chunk_rows` steps
    (default `step_columns.CHUNK_ROWS`) at a time (the result's five per-step fields are
    then `step_columns.ColumnFile`s); None: keep them in memory.
    """
    built = trial_diagram(scenario, calibration, config, model_config)
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    explorer_context = built.explorer.GetMyContextFromRoot(context)
    built.world.set_trial(built.world.GetMyContextFromRoot(context), seed, trial)
    built.explorer.set_trial(explorer_context, seed, trial)
    records = StepColumns(actions, len(built.memories), columns_folder, chunk_rows)  # 65 B an action, or a chunk

    n = len(built.memories)
    # The explorer's step state as a view of the Context's own memory, which Drake's updates
    # write in place (its `step_record` output would make a StepRecord at every event time). Were
    # it ever moved, no record would follow and the count below would say so.
    v = built.explorer.record_vector(explorer_context)

    def monitor(root_context):
        if v[0] > 0.5 and v[1] != records.last_step:  # record_layout: has_record, step, ...; new when its step is
            rec = record_from_vector(v, n)
            records.append(rec)
            if on_action is not None:
                on_action(len(records), rec)
        return None

    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo((actions - 1) * built.period + EXPLORER_OFFSET + 0.125 * built.period)
    monitor(context)
    if len(records) != actions:
        raise RuntimeError(f"trial {trial}: {len(records)} steps recorded, expected {actions}")
    return trial_result(built, context, explorer_context, records)


#: This thread's Diagrams by their settings (`trial_diagram`).
_DIAGRAMS = threading.local()


def trial_diagram(scenario: Scenario, calibration: Calibration, config: ExplorerConfig,
                  model_config: ModelConfig) -> ExplorationDiagram:
    """The exploration Diagram of these settings, built on the first call and kept (per thread,
    the last few settings, keyed by their reprs: equal settings share it): building one costs
    about as much as 40 sampled actions, and a trial needs only a fresh Context."""
    key = (repr(scenario), repr(calibration), repr(config), repr(model_config))
    cache = getattr(_DIAGRAMS, "cache", None)
    if cache is None:
        cache = _DIAGRAMS.cache = {}
    built = cache.get(key)
    if built is None:
        if len(cache) >= 4:
            cache.clear()
        built = cache[key] = build_sampled_exploration(scenario, calibration, config, model_config, 0, 0)
    return built
