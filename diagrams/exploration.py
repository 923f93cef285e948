"""The exploration diagram: model exploration programs driving simulated Dexter.

One Diagram holds the station, perception (one `StereoPerception` of the
stereo pair, segmenting every colour explored), the control basis and the schema policies (one SEARCHTRACK
head layer and, when a REACHTOUCH is explored, REACHTOUCH with both arm
layers), the affordance memories, the model exploration program, the robot
world and the scenario director:

    station images --> perception.<c>_* --> sigma_selector --> schema layer --> station
                                          \\-> sigma_rows ----> robot_world
    explorer.action_request --> robot_world --> <schema>_run --> schema policy
    schema policy.run_state --> robot_world --> colour_index --> sigma_selector
    robot_world.action_outcome --> memory_i, explorer;  memory_i.report --> explorer
    robot_world.scene_request --> director.scene_applied --> robot_world

The schemas are parameterised by the sigma they respond to (paper, Fig. 2
caption): the robot world selects the colour of the behaviour it runs on the
`sigma_selector`, so one control layer serves REACHTOUCH(red), (yellow),
(blue). A top-level SEARCHTRACK (the table experiment) shares the head layer
with REACHTOUCH's SEARCHTRACK sub-schema: its `run` is the sum of the two
commands, only one of which is ever non-zero (the world runs one behaviour at
a time, and execution numbers never collide, `robot_world.execution_number`).

`run_physics_trial` advances a Simulator through a trial; the only work done
outside events is `ScenarioDirector.apply` (see systems/scenario_director.py).
"""

from __future__ import annotations

import dataclasses
import time

from pydrake.geometry import StartMeshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import Adder

from dexter_drake.affordance import GaussianAffordanceModel, ModelConfig
from dexter_drake.atomic_io import write_text
from dexter_drake.diagrams.control import HAND_PRESHAPE, add_perception
from dexter_drake.diagrams.sampled_exploration import trial_result
from dexter_drake.diagrams.schema import add_reachtouch_schema, add_searchtrack_schema, hold_limbs
from dexter_drake.diagrams.station import make_station
from dexter_drake.director import rest_posture
from dexter_drake.errors import ConfigError
from dexter_drake.exploration import ExplorerConfig, StepRecord
from dexter_drake.policy_io import load_shipped_policy
from dexter_drake.robot_world import Behaviours, Phase, WorldParams
from dexter_drake.sampled_world import Calibration, ActionOutcome, OutcomeRecord
from dexter_drake.scenario import Scenario, parse_behaviour
from dexter_drake.schema import get_schema
from dexter_drake.schema_learning import LearningParams, reference_learner
from dexter_drake.systems.affordance_memory import AffordanceMemory
from dexter_drake.systems.explorer import ModelExplorer
from dexter_drake.systems.perception import SIGMA_PORTS
from dexter_drake.systems.robot_world import WORLD_PERIOD, RobotWorld, SigmaRows, SigmaSelector
from dexter_drake.systems.scenario_director import ScenarioDirector

#: Poll period of the explorer and the memories, s: the robot world's, with the
#: memories a quarter and the explorer half a period after the world's tick, so
#: an outcome is learnt from, and the next action chosen, before the world's next
#: tick: one world period between an outcome and the next action.
EXPLORATION_PERIOD = WORLD_PERIOD


@dataclasses.dataclass
class PhysicsExploration:
    """A built exploration diagram and handles to its parts."""

    diagram: object
    station: object
    world: object
    director: object
    memories: list
    explorer: object
    policies: dict
    perception: object
    behaviours: Behaviours
    policy_source: str
    period: float


def schema_learners(learners: dict | None = None) -> tuple[dict, str]:
    """The schemas' learners: given, else each schema's shipped learned policy, else Fig. 2's.

    Returns ({schema: Learner}, source), source naming where each came from,
    e.g. "SEARCHTRACK: shipped, REACHTOUCH: reference" ("reference": Fig. 2's
    policy as a Q table, `schema_learning.reference_learner`, used while no
    learned policy ships for that schema).
    """
    out, where = {}, []
    for s in ("SEARCHTRACK", "REACHTOUCH"):
        if learners and s in learners:
            out[s], src = learners[s], "given"
        else:
            try:
                out[s], src = load_shipped_policy(s).learner, "shipped"
            except ConfigError:
                out[s], src = reference_learner(get_schema(s)), "reference"
        where.append(f"{s}: {src}")
    return out, ", ".join(where)


def build_exploration(scenario: Scenario, calibration: Calibration, config: ExplorerConfig,
                      model_config: ModelConfig, seed: int, trial: int, *, meshcat=None,
                      period: float = EXPLORATION_PERIOD, poll_offsets: tuple[float, float] | None = None,
                      world_params: WorldParams | None = None, learners: dict | None = None,
                      agent_action: bool = False) -> PhysicsExploration:
    """Builds the one Diagram of a physics trial.

    Args:
        scenario: the scene, the behaviours and the control layers' `control:` block.
        calibration: only the affordance models' feature scales (`model_scale`)
            are taken from it, as in the sampled world, so models compare.
        config: the exploration program (its `actions` are the behaviours).
        model_config: prior and magnitude of the Gaussian models.
        seed, trial: keys of every random stream (explorer, director).
        meshcat: optional Meshcat for the station.
        period: explorer and memory poll period, s.
        poll_offsets: (memories', explorer's) poll offsets, s (default a quarter
            and half a period, after the world's tick at 0).
        world_params: the robot world's timing (default: schema limits from
            the policies' LearningParams).
        learners: {schema: Learner}; default `schema_learners()`.
        agent_action: the actions come from the diagram's `agent_action` input
            (an outside agent's), not the explorer's choice (systems/explorer.py).
    """
    behaviours = Behaviours(config.actions)
    memory_offset, explorer_offset = poll_offsets or (period / 4, period / 2)
    learners, source = schema_learners(learners)
    # Perception segments colour (paper, Sec. IV-A); it reads depth only for
    # extended blobs (surfaces), so depth is rendered on demand, never at the
    # camera rate. With `cameras.render_on_demand` colour is too, and only while
    # perception's output is used (the robot world's `perception_active`).
    on_demand = scenario.cameras.render_on_demand
    station = make_station(dataclasses.replace(scenario, cameras=dataclasses.replace(
        scenario.cameras, sample_depth=False)), meshcat, sample_colour=not on_demand)
    builder = DiagramBuilder()
    sd = builder.AddNamedSystem("station", station.diagram)
    selector = builder.AddNamedSystem("sigma_selector", SigmaSelector(behaviours.colours))
    rows = builder.AddNamedSystem("sigma_rows", SigmaRows(behaviours))

    # The control basis and the schemas, on the selected sigma.
    st = add_searchtrack_schema(builder, station, sd, selector, "selected", learners["SEARCHTRACK"], None,
                                learn=False, seed=seed)
    seen = add_perception(builder, station, sd, behaviours.colours, st.head.kinematics, gated=on_demand)
    for c in behaviours.colours:
        for name in SIGMA_PORTS:
            builder.Connect(seen.sigma_port(c, name), selector.GetInputPort(f"{c}_{name}"))
        builder.Connect(seen.sigma_port(c, "left_blob"), rows.GetInputPort(f"{c}_left_blob"))
        builder.Connect(seen.sigma_port(c, "stereo"), rows.GetInputPort(f"{c}_stereo"))
    policies = {"SEARCHTRACK": st.policy}
    references = {"head": st.head.reference}
    st_run_sources = []
    latches = []
    if "REACHTOUCH" in behaviours.schemas:
        rt = add_reachtouch_schema(builder, station, sd, selector, "selected", st, learners["REACHTOUCH"], None,
                                   learn=False, seed=seed)
        policies["REACHTOUCH"] = rt.policy
        st_run_sources.append(rt.searchtrack_run)
        for limb in rt.limbs.values():
            references.update(limb.references)
            latches += [ap.GetOutputPort("latched") for ap in limb.approaches.values()]
    else:
        hold_limbs(builder, station, sd)

    # The robot world and the director.
    if world_params is None:
        lp = LearningParams()
        world_params = WorldParams.for_cameras(scenario.cameras,
                                               tuple((s, lp.limit(get_schema(s))) for s in behaviours.schemas))
    world = builder.AddNamedSystem("robot_world", RobotWorld(behaviours, world_params,
                                                             latches=len(latches) if on_demand else 0))
    builder.Connect(world.GetOutputPort("colour_index"), selector.GetInputPort("colour_index"))
    if on_demand:  # perception looks only while its output is read (systems/robot_world.py)
        for k, latched in enumerate(latches):
            builder.Connect(latched, world.GetInputPort(f"latched_{k}"))
        builder.Connect(world.GetOutputPort("perception_active"), seen.GetInputPort("active"))
    builder.Connect(rows.GetOutputPort("sigma_rows"), world.GetInputPort("sigma_rows"))
    for schema, policy in policies.items():
        if schema in behaviours.schemas:
            builder.Connect(policy.GetOutputPort("run_state"), world.run_state_port(schema))
    if "SEARCHTRACK" in behaviours.schemas:
        st_run_sources.append(world.run_port("SEARCHTRACK"))
    if "REACHTOUCH" in behaviours.schemas:
        builder.Connect(world.run_port("REACHTOUCH"), policies["REACHTOUCH"].GetInputPort("run"))
    if len(st_run_sources) == 1:
        builder.Connect(st_run_sources[0], st.policy.GetInputPort("run"))
    else:
        st_run = builder.AddNamedSystem("SEARCHTRACK_run", Adder(len(st_run_sources), 1))
        for k, src in enumerate(st_run_sources):
            builder.Connect(src, st_run.get_input_port(k))
        builder.Connect(st_run.get_output_port(), st.policy.GetInputPort("run"))
    rest = rest_posture(station.info.resources,
                        HAND_PRESHAPE if "REACHTOUCH" in behaviours.schemas else None)
    director = builder.AddNamedSystem("scenario_director", ScenarioDirector(scenario, seed, trial, rest))
    director.bind(station, references)
    builder.Connect(world.GetOutputPort("scene_request"), director.GetInputPort("scene_request"))
    builder.Connect(director.GetOutputPort("scene_applied"), world.GetInputPort("scene_applied"))

    # The affordance memories and the model exploration program.
    explorer = builder.AddNamedSystem("explorer", ModelExplorer(config, seed, trial, period,
                                                                agent_action=agent_action, offset=explorer_offset))
    if agent_action:
        builder.ExportInput(explorer.GetInputPort("agent_action"), "agent_action")
    memories = []
    for i, name in enumerate(config.actions):
        model = GaussianAffordanceModel(behaviours.dim(i), dataclasses.replace(
            model_config, feature_scale=tuple(calibration.behaviour(parse_behaviour(name)[0]).model_scale)))
        memory = builder.AddNamedSystem(f"memory_{name}", AffordanceMemory(
            i, model, period, config.surprise, offset=memory_offset))
        builder.Connect(world.GetOutputPort("action_outcome"), memory.GetInputPort("action_outcome"))
        builder.Connect(memory.GetOutputPort("report"), explorer.model_report_port(i))
        if explorer.model_port(i) is not None:  # a reward family that reads models
            builder.Connect(memory.GetOutputPort("model"), explorer.model_port(i))
        builder.Connect(explorer.GetOutputPort(f"quiescence_{i}"), memory.GetInputPort("quiescence"))
        memories.append(memory)
    builder.Connect(world.GetOutputPort("action_outcome"), explorer.GetInputPort("action_outcome"))
    builder.Connect(explorer.GetOutputPort("action_request"), world.GetInputPort("action_request"))
    builder.ExportOutput(sd.GetOutputPort("object_poses"), "object_poses")
    builder.ExportOutput(world.GetOutputPort("phase"), "world_phase")
    diagram = builder.Build()
    diagram.set_name(f"exploration_{scenario.name}")
    return PhysicsExploration(diagram, station, world, director, memories, explorer, policies, seen,
                              behaviours, source, period)


@dataclasses.dataclass
class PhysicsTrial:
    """One physics trial: the step records, the world's outcomes and the costs.

    Attributes:
        result: per-step arrays, as `diagrams.sampled_exploration.TrialResult`.
        outcomes: the world's outcomes, in request order.
        records: the executed behaviours with features, for `fit_calibration`.
        wall_s: wall-clock time of the trial, s.
        sim_s: simulated time, s.
        action_sim_s: per action, simulated time from its request to its outcome, s.
        policy_source: where the schemas' policies came from.
        run_cpu_s: per action, this process's CPU time while its schema ran (the
            world's RUNNING phase; 0 for NOOP), s: a behaviour's own cost.
    """

    result: object
    outcomes: list[ActionOutcome]
    records: list[OutcomeRecord]
    wall_s: float
    sim_s: float
    action_sim_s: list[float]
    policy_source: str
    run_cpu_s: list[float] = dataclasses.field(default_factory=list)


def run_physics_trial(scenario: Scenario, calibration: Calibration, config: ExplorerConfig,
                      model_config: ModelConfig, seed: int, trial: int, actions: int, *,
                      record: str | None = None, built: PhysicsExploration | None = None,
                      on_action=None) -> PhysicsTrial:
    """Simulates one trial of `actions` actions on the simulated robot.

    The Simulator runs until a monitor sees either a scene the director must
    apply (it stops, the director's hook writes the scene, the run goes on) or
    the last step's record.

    Args:
        scenario, calibration, config, model_config, seed, trial: as `build_exploration`.
        actions: actions in the trial.
        record: write a Meshcat HTML replay of the trial here.
        built: an already built diagram (tests), instead of building one.
        on_action: called with (step, StepRecord) after each step (progress).
    """
    wall = time.perf_counter()
    meshcat = None
    if record:
        meshcat = StartMeshcat()
    if built is None:
        built = build_exploration(scenario, calibration, config, model_config, seed, trial, meshcat=meshcat)
    simulator = Simulator(built.diagram)
    simulator.set_target_realtime_rate(0.0)
    context = simulator.get_mutable_context()
    explorer_context = built.explorer.GetMyContextFromRoot(context)
    world_context = built.world.GetMyContextFromRoot(context)
    director_context = built.director.GetMyContextFromRoot(context)
    records: list[StepRecord] = []
    outcomes: list[ActionOutcome] = []
    started: dict[int, float] = {}
    durations: list[float] = []
    run_start: dict[int, float] = {}  # request id -> process CPU time when its schema started, s
    run_cpu: dict[int, float] = {}  # request id -> CPU time while its schema ran, s

    def monitor(root_context):
        s = built.world.world_state(world_context)
        if s.request_id >= 0 and s.request_id not in started:
            started[s.request_id] = root_context.get_time()
        if s.phase == Phase.RUNNING:
            if s.request_id not in run_start:
                run_start[s.request_id] = time.process_time()
        elif s.request_id in run_start and s.request_id not in run_cpu:
            run_cpu[s.request_id] = time.process_time() - run_start[s.request_id]
        if s.outcome.request_id >= 0 and (not outcomes or outcomes[-1].request_id != s.outcome.request_id):
            outcomes.append(s.outcome)
            durations.append(root_context.get_time() - started.get(s.outcome.request_id, 0.0))
        rec = built.explorer.record(explorer_context)  # a cached output: recomputed only when it changes
        if rec is not None and (not records or rec.step != records[-1].step):
            records.append(rec)
            if on_action is not None:
                on_action(len(records), rec)
        if len(records) >= actions:
            return EventStatus.ReachedTermination(built.diagram, "trial done")
        # The world asks for a scene only by entering SCENE, and leaves SCENE only once it is applied.
        if s.phase == Phase.SCENE and built.director.pending_in(director_context) is not None:
            return EventStatus.ReachedTermination(built.diagram, "scene change")
        return EventStatus.DidNothing()

    built.director.apply(context, 0)
    if meshcat is not None:
        meshcat.StartRecording()
    simulator.set_monitor(monitor)
    simulator.Initialize()
    p = built.world.params
    per_action = max(p.limit(s) for s in built.behaviours.schemas) + p.settle + p.noop_duration + 1.0
    t_limit = actions * per_action + 1.0
    while len(records) < actions:
        simulator.AdvanceTo(t_limit)
        if len(records) >= actions:
            break
        if built.director.pending(context) is not None:
            built.director.apply(context)
        elif context.get_time() >= t_limit - 1e-9:
            raise RuntimeError(f"trial {trial}: {len(records)} of {actions} actions in {t_limit:.0f} s simulated")
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        write_text(record, meshcat.StaticHtml())
    records = records[:actions]
    result = trial_result(built, context, explorer_context, records)
    names = built.behaviours.names
    fit = [OutcomeRecord(names[o.action], bool(o.success), tuple(o.features))
           for o in outcomes[:actions] if 0 <= o.action < len(names) and len(o.features) == built.behaviours.dim(o.action)]
    run_cpu_s = [run_cpu.get(o.request_id, 0.0) for o in outcomes[:actions]]
    return PhysicsTrial(result, outcomes[:actions], fit, time.perf_counter() - wall, context.get_time(),
                        durations[:actions], built.policy_source, run_cpu_s)
