"""The world on the simulated robot, as a pure state machine (no Drake here).

`dexter_drake.systems.robot_world.RobotWorld` wraps `world_step` in a periodic
unrestricted update event. It honours the explorer's port contract
(`dexter_drake.systems.explorer`): it answers each `action_request`
[request_id, action] once, when the action is done, with the same
`dexter_drake.sampled_world.ActionOutcome` the sampled world emits. One action:

1. IDLE: a new request arrives. For a behaviour, its features f are read from
   sigma *now*, with the robot at rest (Sec. III: "measured immediately before
   each action was run"), its colour is selected on the schema layer's sigma
   switch and its schema is started (a new execution number on its `run`).
   For NOOP, time passes with the robot at rest (`noop_duration`).
2. RUNNING: the schema runs on the physics until its run state reports the
   execution ended; success is "MMI reward came" (mmi_reward > 0). A schema
   that overruns its time limit plus `slack` is stopped and counts as failure.
3. SCENE: the world asks the scenario director for the scene of the next step
   (relocations, appearances, displacements, robot at rest) and waits until it
   is applied.
4. SETTLE: after `settle` seconds at rest, the context every behaviour would
   perceive now and which stimuli are present ("-" otherwise) are read, and
   the outcome is emitted. For its first `perception_gap` seconds perception
   does not look (its velocity filters restart on the new scene); then it
   segments at least two frames of the scene at rest.

Trial start is steps 3-4 for step 0, with no outcome emitted.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Sequence

import numpy as np

from dexter_drake import perception as P
from dexter_drake.sampled_world import FEATURE_DIMS, ActionOutcome
from dexter_drake.scenario import Cameras, parse_behaviour

#: Width of a behaviour's row in `sigma_rows`: [defined, f_0 .. f_6].
ROW = 8


class Phase(enum.IntEnum):
    SCENE = 0
    SETTLE = 1
    IDLE = 2
    RUNNING = 3
    NOOP = 4


def settle_timing(cameras: Cameras) -> tuple[float, float]:
    """(settle, perception gap), s, for frames at `cameras.rate` Hz: the gap is
    `settle_gap_frames` camera periods, the settle that plus `settle_frames`."""
    return ((cameras.settle_gap_frames + cameras.settle_frames) / cameras.rate,
            cameras.settle_gap_frames / cameras.rate)


@dataclasses.dataclass(frozen=True)
class WorldParams:
    """Timing of the robot world, s.

    Attributes:
        settle: rest after a scene change before the context is read (the gap
            and two camera periods: `for_cameras`; the defaults are those of the
            default `Cameras`).
        perception_gap: the settle's first seconds, in which perception does
            not look (>= one camera period, so one of its updates falls in
            the gap and resets its velocity filters; 0: it looks throughout).
        noop_duration: how long NOOP lets time pass (two camera frames: the
            robot stays at rest, and the settle that follows every action
            already gives perception fresh frames of the next scene, so a
            longer NOOP only costs simulated time; docs/closing_the_loop.md).
        limits: per schema name, its time limit (the schema's own).
        slack: extra time beyond a schema's limit before it is stopped.
    """

    settle: float = settle_timing(Cameras())[0]
    perception_gap: float = settle_timing(Cameras())[1]
    noop_duration: float = 0.2
    limits: tuple[tuple[str, float], ...] = ()
    slack: float = 1.0

    def limit(self, schema: str) -> float:
        return dict(self.limits).get(schema, 10.0) + self.slack

    @staticmethod
    def for_cameras(cameras: Cameras, limits: tuple[tuple[str, float], ...] = ()) -> "WorldParams":
        """The timing implied by a scenario's `Cameras` (`settle_timing`)."""
        settle, gap = settle_timing(cameras)
        return WorldParams(settle=settle, perception_gap=gap, limits=limits)


@dataclasses.dataclass(frozen=True)
class WorldState:
    """The robot world's abstract state (immutable; a Drake clone shares it).

    Attributes:
        phase: where the world is in the action cycle.
        t0: simulated time the phase began, s.
        request_id: the request being served (-1 at the start).
        action: its action index.
        features: f measured before the behaviour started (() for NOOP / absent).
        success: MMI reward came.
        scene_step: the scene step asked of the director.
        outcome: the last outcome emitted.
    """

    phase: Phase
    t0: float
    request_id: int
    action: int
    features: tuple[float, ...]
    success: bool
    scene_step: int
    outcome: ActionOutcome

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self


@dataclasses.dataclass(frozen=True)
class Commands:
    """What the world commands this tick.

    Attributes:
        run: per top-level schema, its `run` input (execution number, 0 stops).
        colour: index of the selected colour (into the world's colour list).
        scene_request: the step whose scene the director should apply.
    """

    run: tuple[float, ...]
    colour: int
    scene_request: int


class Behaviours:
    """The behaviours the world can run: names, schemas, colours.

    Args:
        names: e.g. ("REACHTOUCH(red)", ...), NOOP excluded.
    """

    def __init__(self, names: Sequence[str]):
        self.names = tuple(names)
        parsed = [parse_behaviour(n) for n in self.names]
        self.schema_of = tuple(s for s, _ in parsed)
        self.colour_of = tuple(c for _, c in parsed)
        self.schemas = tuple(dict.fromkeys(self.schema_of))
        self.colours = tuple(dict.fromkeys(self.colour_of))

    @property
    def noop(self) -> int:
        return len(self.names)

    def dim(self, i: int) -> int:
        return FEATURE_DIMS[self.schema_of[i]]


def behaviour_features(schema: str, left_blob: Sequence[float], stereo: Sequence[float]) -> np.ndarray | None:
    """The paper's f for one behaviour from its colour's sigma, or None if not perceived.

    SEARCHTRACK: f_s = [u, v, u_dot, v_dot, gamma_u] of the left image blob (px,
    px/s, px^2). REACHTOUCH: f_r = [x (3), x_dot (3), gamma_x] of the stereo
    triangulation (m, m/s, m^3). Non-finite values read as not perceived.
    """
    if schema == "SEARCHTRACK":
        b = np.asarray(left_blob, float)
        if not b[P.BLOB_FOUND] > 0.5:
            return None
        f = np.array([b[P.BLOB_U], b[P.BLOB_V], b[P.BLOB_UDOT], b[P.BLOB_VDOT], b[P.BLOB_AREA]])
    else:
        s = np.asarray(stereo, float)
        if not s[P.STEREO_FOUND] > 0.5:
            return None
        f = np.concatenate([s[P.STEREO_X], s[P.STEREO_XDOT], [s[P.STEREO_VOLUME]]])
    return f if np.all(np.isfinite(f)) else None


def sigma_rows(behaviours: Behaviours, blobs: dict[str, np.ndarray], stereos: dict[str, np.ndarray]) -> np.ndarray:
    """(n, ROW): per behaviour [defined, f padded with zeros]; no NaN leaves."""
    out = np.zeros((len(behaviours.names), ROW))
    for i, (schema, colour) in enumerate(zip(behaviours.schema_of, behaviours.colour_of)):
        f = behaviour_features(schema, blobs[colour], stereos[colour])
        if f is not None:
            out[i, 0] = 1.0
            out[i, 1:1 + len(f)] = f
    return out


def perceived(behaviours: Behaviours, rows: np.ndarray) -> tuple[tuple[bool, ...], np.ndarray]:
    """(defined, context) of an ActionOutcome from `sigma_rows`: context NaN where undefined."""
    rows = np.asarray(rows, float).reshape(len(behaviours.names), ROW)
    defined = tuple(bool(r[0] > 0.5 and np.all(np.isfinite(r))) for r in rows)
    context = np.full((len(behaviours.names), 7), np.nan)
    for i, ok in enumerate(defined):
        if ok:
            d = behaviours.dim(i)
            context[i, :d] = rows[i, 1:1 + d]
    return defined, context


def initial_state(behaviours: Behaviours) -> WorldState:
    n = len(behaviours.names)
    none = ActionOutcome(-1, -1, False, (), (True,) * n, np.full((n, 7), np.nan))
    return WorldState(Phase.SCENE, 0.0, -1, -1, (), False, 0, none)


def execution_number(request_id: int) -> int:
    """The `run` number of the schema serving request `request_id`: request_id + 1.

    Unique within a trial, and below `schema_learning.SUB_EPISODE_STRIDE` for
    trials shorter than it, so a top-level SEARCHTRACK never reuses a number
    REACHTOUCH gives its SEARCHTRACK sub-schema (execution * stride + invocation).
    """
    return int(request_id) + 1


def commands(behaviours: Behaviours, s: WorldState) -> Commands:
    """The outputs implied by a state."""
    run = [0.0] * len(behaviours.schemas)
    colour = 0
    if 0 <= s.action < behaviours.noop:
        colour = behaviours.colours.index(behaviours.colour_of[s.action])
        if s.phase == Phase.RUNNING:
            k = behaviours.schemas.index(behaviours.schema_of[s.action])
            run[k] = float(execution_number(s.request_id))
    return Commands(tuple(run), colour, s.scene_step)


def perception_needed(phase: Phase, latched: bool, in_phase: float = math.inf, gap: float = 0.0) -> bool:
    """Whether anything reads perception's output in this phase.

    The world reads it at SETTLE (the context every behaviour would perceive)
    and IDLE (the features, when a request comes); a running schema reads it
    unless REACHTOUCH's reach has latched its target (the approach reference
    then holds it and the touch reads the load cells; SEARCHTRACK never
    latches). During NOOP and SCENE the robot is at rest and nothing reads it,
    nor in SETTLE's first `gap` seconds (`in_phase`: time since the phase
    began, s), so a scene change is never differenced by the velocity filters.
    """
    if phase == Phase.SETTLE:
        return bool(in_phase >= gap - 1e-9)
    return phase == Phase.IDLE or (phase == Phase.RUNNING and not latched)


@dataclasses.dataclass(frozen=True)
class RunView:
    """What the world reads of a top-level schema's run state."""

    episode: int
    running: bool
    ended: bool
    mmi_reward: float


def world_step(behaviours: Behaviours, params: WorldParams, s: WorldState, t: float,
               request: Sequence[float], rows: np.ndarray, scene_applied: int,
               runs: Sequence[RunView]) -> WorldState | None:
    """One tick of the robot world; None when nothing changes.

    Args:
        behaviours: the behaviours (NOOP is index len(names)).
        params: timing.
        s: the current state.
        t: simulated time, s.
        request: the explorer's [request_id, action] (NaN: none).
        rows: `sigma_rows` now.
        scene_applied: the last scene step the director applied (-1: none).
        runs: per top-level schema (behaviours.schemas order), its run state.
    """
    if s.phase == Phase.SCENE:
        if scene_applied >= s.scene_step:
            return dataclasses.replace(s, phase=Phase.SETTLE, t0=t)
        return None
    if s.phase == Phase.SETTLE:
        if t - s.t0 < params.settle - 1e-9:
            return None
        defined, context = perceived(behaviours, rows)
        if s.request_id < 0:
            outcome = ActionOutcome(-1, -1, False, (), defined, context)
        else:
            outcome = ActionOutcome(s.request_id, s.action, s.success, s.features, defined, context)
        return dataclasses.replace(s, phase=Phase.IDLE, t0=t, outcome=outcome)
    if s.phase == Phase.IDLE:
        req = np.asarray(request, float)
        if req.shape != (2,) or not np.all(np.isfinite(req)):
            return None
        request_id, action = int(req[0]), int(req[1])
        if request_id <= s.outcome.request_id or not 0 <= action <= behaviours.noop:
            return None
        if action == behaviours.noop:
            return dataclasses.replace(s, phase=Phase.NOOP, t0=t, request_id=request_id, action=action,
                                       features=(), success=False)
        defined, context = perceived(behaviours, rows)
        f = tuple(float(x) for x in context[action, :behaviours.dim(action)]) if defined[action] else ()
        return dataclasses.replace(s, phase=Phase.RUNNING, t0=t, request_id=request_id, action=action,
                                   features=f, success=False)
    if s.phase == Phase.NOOP:
        if t - s.t0 < params.noop_duration - 1e-9:
            return None
        return dataclasses.replace(s, phase=Phase.SCENE, t0=t, scene_step=s.request_id + 1)
    # RUNNING
    k = behaviours.schemas.index(behaviours.schema_of[s.action])
    run = runs[k]
    done = run.episode == execution_number(s.request_id) and run.ended
    if done or t - s.t0 > params.limit(behaviours.schema_of[s.action]):
        success = bool(done and math.isfinite(run.mmi_reward) and run.mmi_reward > 0.0)
        return dataclasses.replace(s, phase=Phase.SCENE, t0=t, success=success, scene_step=s.request_id + 1)
    return None
