"""Running schemas on the simulated station: executions, greedy runs and learning.

The protocol around the schema station (diagrams/schema.py builds it):

`SchemaExecutor` runs one execution of a top-level `SchemaPolicy` at a time on
a live Context without restarting the Simulator: it sets the diagram's `run`
input to a new execution number, advances until the schema's outcome is set,
and reads the outcome, the MMI reward and the duration. Learning is the same
loop with a learning SchemaPolicy: the Q updates happen in its events, and the
learner stays in the Context between executions.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from typing import Callable

import numpy as np

from pydrake.geometry import StartMeshcat
from pydrake.systems.analysis import Simulator

from dexter_drake.atomic_io import write_text
from dexter_drake.diagrams.control import HAND_PRESHAPE
from dexter_drake.diagrams.schema import SchemaStation, make_schema_station
from dexter_drake.qlearning import rng_stream
from dexter_drake.scenario import Scenario, resolve_scenario
from dexter_drake.schema import Outcome
from dexter_drake.schema_learning import RunState, Transition, new_learner
from dexter_drake.systems.schema_policy import SchemaPolicy


@dataclasses.dataclass
class ExecutionResult:
    """What one schema execution did.

    Attributes:
        schema: e.g. "REACHTOUCH(red)".
        outcome: success, failure or undefined.
        mmi_reward: MMI reward collected.
        duration_s: simulated time from start to end, s.
        wall_s: wall-clock time of the execution, s.
        episode: the execution number.
        arm: the arm bound by REACHTOUCH ("" otherwise).
        features: the paper's f measured on sigma just before the start.
        transitions: the decision steps taken.
    """

    schema: str
    outcome: Outcome
    mmi_reward: float
    duration_s: float
    wall_s: float
    episode: int
    arm: str = ""
    features: list[float] = dataclasses.field(default_factory=list)
    transitions: list[Transition] = dataclasses.field(default_factory=list)

    def to_json(self) -> dict:
        """The one-line JSON of `dexter-drake run-schema --json`."""
        return {"schema": self.schema, "outcome": self.outcome.value, "mmi_reward": self.mmi_reward,
                "duration_s": round(self.duration_s, 6), "arm": self.arm,
                "features": [float(x) for x in self.features]}


class SchemaExecutor:
    """Runs executions of a schema on a live Simulator.

    Args:
        simulator: a Simulator of the diagram that holds `policy`.
        policy: the top-level SchemaPolicy.
        run_port: the diagram's input port wired to `policy`'s `run` input.
        poll: simulated time between checks of the outcome, s.
        slack: extra simulated time allowed beyond the schema's time limit, s.
    """

    def __init__(self, simulator, policy: SchemaPolicy, run_port, *, poll: float = 0.2,
                 slack: float = 1.0):
        self._simulator = simulator
        self._policy = policy
        self._run_port = run_port
        self._poll = poll
        self._slack = slack

    @property
    def policy(self) -> SchemaPolicy:
        return self._policy

    def policy_context(self):
        return self._policy.GetMyContextFromRoot(self._simulator.get_context())

    def run_state(self) -> RunState:
        return self._policy.run_state(self.policy_context())

    def start(self, episode: int | None = None) -> int:
        """Starts execution `episode` (default: the next number) at the current time."""
        if episode is None:
            episode = self.run_state().episode + 1
        self._run_port.FixValue(self._simulator.get_mutable_context(), [float(episode)])
        return int(episode)

    def stop(self) -> None:
        """Stops the schema (its predicate becomes X at the next decision tick)."""
        self._run_port.FixValue(self._simulator.get_mutable_context(), [0.0])

    def advance(self, dt: float | None = None) -> RunState:
        """Advances the simulation by `dt` (default: one poll) and returns the run state."""
        context = self._simulator.get_context()
        self._simulator.AdvanceTo(context.get_time() + (self._poll if dt is None else dt))
        return self.run_state()

    def run(self, name: str, episode: int | None = None, *, arm: Callable[[], str] | None = None,
            features: list[float] | None = None) -> ExecutionResult:
        """Runs one execution to its end and returns what happened.

        Args:
            name: the schema's name for the result, e.g. "REACHTOUCH(red)".
            episode: the execution number (default: the next one).
            arm: polled while the execution runs; the last non-empty answer is
                the bound arm reported.
            features: the features measured before the start.
        """
        wall = time.perf_counter()
        episode = self.start(episode)
        t0 = self._simulator.get_context().get_time()
        limit = self._policy.params.limit(self._policy.spec) + self._slack
        bound = ""
        while True:
            run = self.advance()
            if arm is not None:
                bound = arm() or bound  # the binding is released when the execution ends
            if run.episode == episode and not run.running and run.outcome is not None:
                break
            if self._simulator.get_context().get_time() - t0 > limit:
                break
        run = self.run_state()
        outcome = run.outcome if run.outcome is not None else Outcome.FAILURE
        end = run.ended_at if run.outcome is not None else self._simulator.get_context().get_time()
        return ExecutionResult(schema=name, outcome=outcome, mmi_reward=run.mmi_reward,
                               duration_s=end - run.started_at, wall_s=time.perf_counter() - wall,
                               episode=episode, arm=bound, features=features or [],
                               transitions=list(run.history))


PURPOSE_PLACEMENT = 11  # rng_stream purpose of start poses and placements

#: Head poses from which SEARCHTRACK starts in learning (pan, tilt ranges, rad):
#: the whole range the head allows, so the stimulus is in view or not.
HEAD_START = ((-1.2, 1.2), (-0.6, 0.4))

#: Share of REACHTOUCH learning episodes that start with the head looking at the
#: target (`gaze_at`); the others start from a random head pose over HEAD_START,
#: where the target is rarely in view. Fig. 2's (XXX) -> c_reach ◁ c_touch is the
#: better first action only if the target is often in view at the start; from
#: random poses alone (the second session's 80 episodes: never in view) SEARCHTRACK
#: first wins, and from the home gaze in half the episodes (the first reach found
#: the target in 37 % of them; perception misses 1 placement in 8 from the home
#: gaze) the fourth session's two runs tied it with c_reach (docs/schemas.md).
#: 0.75 is the share of the test double the learner was validated on
#: (tests/schema_doubles.py).
REACHTOUCH_START_IN_VIEW = 0.75


@dataclasses.dataclass
class RobotLearning:
    """What `learn_on_robot` produced."""

    learner: object
    curve: list[float]
    transitions: list[Transition]
    results: list[ExecutionResult]
    scenario: str


def _scenario(scenario, schema: str):
    """(Scenario, its name) of a Scenario, a shipped name or a YAML path (None: the schema's default)."""
    if isinstance(scenario, Scenario):
        return scenario, scenario.name
    default = "table" if schema == "SEARCHTRACK" else "station"
    return resolve_scenario(scenario or default), str(scenario or default)


def random_head(seed: int, episode: int) -> list[float]:
    """A seeded random head pose (pan, tilt; rad) over `HEAD_START`."""
    rng = rng_stream(seed, episode, 0, PURPOSE_PLACEMENT)
    return [rng.uniform(*HEAD_START[0]), rng.uniform(*HEAD_START[1])]


def gaze_at(ss: SchemaStation, context, point, start, iterations: int = 6) -> list[float]:
    """The head pose (pan, tilt; rad) that centres `point` (m, world) in the two
    cameras on average: Gauss-Newton from `start` on the camera frames' forward
    kinematics (no rendering), within the head's joint limits.

    Leaves the head at the result in `context` (root). Used to start REACHTOUCH
    learning episodes with the target in view; the camera frames ("left_camera",
    "right_camera") follow Drake's convention (+z along the optical axis).
    """
    plant = ss.station.plant
    pc = plant.GetMyContextFromRoot(context)
    target = np.asarray(point, float)

    def offset(q):
        ss.set_positions(context, "head", q)
        e = np.zeros(2)
        for side in ("left", "right"):
            X = plant.GetFrameByName(f"{side}_camera").CalcPoseInWorld(pc)
            d = X.inverse().multiply(target)
            e += 0.5 * np.array([d[0] / d[2], d[1] / d[2]])  # tangent of the angle off the axis
        return e

    res = ss.station.info.resources["head"]
    lo, hi = np.asarray(res.position_lower[:2], float), np.asarray(res.position_upper[:2], float)
    q = np.asarray(start, float).copy()
    for _ in range(iterations):
        e = offset(q)
        jac = np.column_stack([(offset(q + h) - e) / 1e-4 for h in np.eye(2) * 1e-4])
        q = np.clip(q - np.linalg.lstsq(jac, e, rcond=None)[0], lo, hi)
    ss.set_positions(context, "head", q)
    return [float(v) for v in q]


def reachtouch_start_in_view(seed: int, episode: int) -> bool:
    """Does REACHTOUCH learning episode `episode` start looking at the target?
    (True in a share `REACHTOUCH_START_IN_VIEW` of episodes, seeded.)"""
    return bool(rng_stream(seed, episode, 2, PURPOSE_PLACEMENT).random() < REACHTOUCH_START_IN_VIEW)


def prepare_start(ss: SchemaStation, context, seed: int, episode: int, *, head=None, placement=None) -> None:
    """Puts the robot at its start: home posture, preshaped hands, and for learning
    SEARCHTRACK a random head pose; for REACHTOUCH the target object at `placement`."""
    for name, res in ss.station.info.resources.items():
        q = HAND_PRESHAPE if name.endswith("_hand") and ss.policy.spec.name == "REACHTOUCH" else res.home
        ss.set_positions(context, name, q)
    if head is None and ss.policy.spec.name == "SEARCHTRACK":
        head = random_head(seed, episode)
    if head is not None:
        ss.set_positions(context, "head", head)
    if placement is not None:
        name = next(o.name for o in ss.station.info.scenario.objects
                    if o.colour == ss.colour and o.shape == "ball")
        ss.set_object_position(context, name, placement)


def _fresh_simulator(ss: SchemaStation, learner=None):
    simulator = Simulator(ss.diagram)
    simulator.set_target_realtime_rate(0.0)
    context = simulator.get_mutable_context()
    if learner is not None:
        ss.policy.set_learner(ss.policy.GetMyMutableContextFromRoot(context), learner)
    return simulator, context


class RobotSchemaRunner:
    """Runs greedy executions of a learned schema on the simulated station.

    The diagram is built once; each `run` starts from a fresh Context (home
    posture, the given head pose and placement) so runs are independent and
    reproducible.

    Args:
        policy: a `dexter_drake.policy_io.SchemaPolicy`.
        colour: the colour class of the schema's sigma.
        scenario: a shipped scenario name or a YAML path (default: table for
            SEARCHTRACK, station for REACHTOUCH).
        sub_learners: learners of sub-schemas (default: shipped policies).
        meshcat: optional Meshcat (for recordings).
    """

    def __init__(self, policy, colour: str, scenario=None, *, sub_learners=None, meshcat=None):
        self.policy = policy
        self.colour = colour
        sc, self.scenario = _scenario(scenario, policy.spec.name)
        self.meshcat = meshcat
        self.station = make_schema_station(sc, policy.spec.name, colour, policy.learner, policy.params,
                                           sub_learners=sub_learners, meshcat=meshcat)

    def run(self, *, seed: int = 0, head=None, placement=None) -> ExecutionResult:
        """One execution from a fresh start; the features are read just before it."""
        ss = self.station
        simulator, context = _fresh_simulator(ss)
        prepare_start(ss, context, seed, 1, head=head, placement=placement)
        simulator.Initialize()
        features = _features_before_start(ss, simulator)
        executor = SchemaExecutor(simulator, ss.policy, ss.diagram.GetInputPort("run"))
        wall = time.perf_counter()
        result = executor.run(f"{self.policy.spec.name}({self.colour})", 1,
                              arm=lambda: ss.arm(simulator.get_context()), features=features)
        result.wall_s = time.perf_counter() - wall
        self.last_simulator = simulator
        return result


def run_on_robot(policy, colour: str, scenario=None, *, seed: int = 0, record: str | None = None,
                 head=None, placement=None) -> ExecutionResult:
    """Runs one greedy execution of a learned schema on the simulated station.

    Args:
        policy: a `dexter_drake.policy_io.SchemaPolicy`.
        colour: the colour class of the schema's sigma.
        scenario: a shipped scenario name or a YAML path.
        seed: seed of the start pose (SEARCHTRACK: a random head pose).
        record: write a Meshcat HTML replay here.
        head: a head pose (pan, tilt; rad) instead of the seeded one.
        placement: where to put the target ball (m, world), if any.
    """
    meshcat = None
    if record:
        meshcat = StartMeshcat()
    runner = RobotSchemaRunner(policy, colour, scenario, meshcat=meshcat)
    if meshcat is not None:
        meshcat.StartRecording()
    result = runner.run(seed=seed, head=head, placement=placement)
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        write_text(record, meshcat.StaticHtml())
    return result


def _features_before_start(ss: SchemaStation, simulator) -> list[float]:
    """f on sigma just before the schema starts: the robot rests for one camera
    period first, so perception has seen the scene ([] if the stimulus is not in view)."""
    executor = SchemaExecutor(simulator, ss.policy, ss.diagram.GetInputPort("run"))
    executor.stop()
    period = 1.0 / ss.station.info.scenario.cameras.rate
    simulator.AdvanceTo(simulator.get_context().get_time() + 1.5 * period)
    return ss.features(simulator.get_context())


def learn_on_robot(spec, colour: str, scenario, episodes: int, seed: int, params, *,
                   progress: bool = False) -> RobotLearning:
    """Q-learning with the MMI on the simulated station, the updates in Drake events.

    Each episode starts from a fresh Context (the learner carried over into
    its abstract state) with a seeded random start (SEARCHTRACK: head pose;
    REACHTOUCH: the target's placement on the table, and the head looking at it
    in a share `REACHTOUCH_START_IN_VIEW` of episodes, else a random head pose),
    and runs one execution.
    """
    sc, scenario_name = _scenario(scenario, spec.name)
    ss = make_schema_station(sc, spec.name, colour, None, params, learn=True, seed=seed)
    learner = new_learner(spec, params)
    curve, transitions, results = [], [], []
    for episode in range(1, episodes + 1):
        simulator, context = _fresh_simulator(ss, learner)
        placement = head = None
        in_view = False
        if spec.name == "REACHTOUCH":
            # The ball in view in some starts, out of view in others, so the learner
            # meets both Fig. 2's (X0-) and its (X--), where SEARCHTRACK is the action.
            placement = random_placement(ss, seed, episode)
            in_view = reachtouch_start_in_view(seed, episode)
            head = None if in_view else random_head(seed, episode)
        prepare_start(ss, context, seed, episode, head=head, placement=placement)
        if in_view:
            gaze_at(ss, context, placement, ss.station.info.resources["head"].home[:2])
        simulator.Initialize()
        executor = SchemaExecutor(simulator, ss.policy, ss.diagram.GetInputPort("run"))
        result = executor.run(f"{spec.name}({colour})", episode, arm=lambda: ss.arm(simulator.get_context()))
        learner = ss.policy.learner(ss.policy.GetMyContextFromRoot(context))
        curve.append(result.mmi_reward)
        transitions += result.transitions
        results.append(result)
        line = (f"{spec.name}({colour}) episode {episode}/{episodes}: {result.outcome.value:9s} "
                f"mean MMI {np.mean(curve):.2f}")
        if progress:
            print(f"\r{line}", end="", file=sys.stderr, flush=True)
        elif episode % 10 == 0 or episode == episodes:
            print(line, file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    return RobotLearning(learner.copy(), curve, transitions, results, scenario_name)


#: Where REACHTOUCH targets are placed in learning (x, y ranges on the table, m).
PLACEMENT_RANGE = ((0.40, 0.62), (-0.35, 0.35))


def random_placement(ss: SchemaStation, seed: int, episode: int) -> list[float]:
    """A seeded random ball placement on the table (resting on its top face)."""
    rng = rng_stream(seed, episode, 1, PURPOSE_PLACEMENT)
    ball = next(o for o in ss.station.info.scenario.objects if o.colour == ss.colour and o.shape == "ball")
    table = next(o for o in ss.station.info.scenario.objects if o.shape == "table")
    radius = ball.size[0] if ball.size else 0.04
    return [rng.uniform(*PLACEMENT_RANGE[0]), rng.uniform(*PLACEMENT_RANGE[1]), table.position[2] + radius]
