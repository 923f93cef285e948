"""The schema-policy LeafSystem: runs (and learns) a schema in a Drake diagram.

It reads the predicate vector of the schema's components (controllers'
predicates and sub-schemas' predicates, in `SchemaSpec.components` order),
selects the active control law, commands the components it runs, and reports
the schema's own predicate (X not running, 0 running, 1 success, "-" no
stimulus or failure) so that schemas nest: REACHTOUCH's `searchtrack`
component is a SEARCHTRACK SchemaPolicy whose `run` input is REACHTOUCH's
command for it and whose `predicate` output is REACHTOUCH's p_st.

The decisions are `dexter_drake.schema_learning.schema_step`, called in a
periodic discrete update event. The learner (Q table and visit counts) and the
execution's run state are numeric discrete state, laid out by
`schema_learning.learner_layout` and `run_layout` and exposed on the state
output ports `learner` and `execution_state`; the random draws come from
rng_stream(seed, episode, decision, ...), so no generator state exists. The
one exception is the execution's history of decision steps, a
variable-length record log that no fixed vector can hold: it is abstract
state, appended by an unrestricted update event at the decision ticks (which
Drake runs before the discrete ones) from the last step held in the numeric
state. A Context is the whole truth: copy it and the learning replays bit for bit.

Ports:
    Inputs:
        `predicates` (n): the components' predicates (Predicate values; NaN or
            junk reads as X). Unconnected: all X.
        `run` (1): <= 0 stops the schema; a positive number k runs execution
            number k, and a change of k starts a new execution. Unconnected:
            execution 1 runs from the start.
    Outputs (none depends on an input, so schemas can be wired in loops):
        `component_commands` (n): per component, 0 (not running), 1 (a
            primitive controller runs: wire to its `enable`), or the execution
            number for a sub-schema (wire to its `run`).
        `action` (1): the running action's index in `SchemaSpec.actions`, -1
            if none.
        `predicate` (1): the schema's own predicate value.
        `outcome` (1): `dexter_drake.schema.OUTCOME_CODES` (0 while running).
        `mmi_reward` (1): MMI reward collected in the current/last execution.
        `learner`, `execution_state` (state outputs): the discrete state
            groups, for loggers (`VectorLogSink`) and tests.
        `run_state` (abstract RunState): the execution with its history.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from dexter_drake.schema import SchemaSpec, outcome_from_code, schema_predicate, state_key
from dexter_drake.schema_learning import (Learner, LearningParams, RunState, Transition, idle_state,
                                          learner_from_vector, learner_layout, learner_to_vector,
                                          new_learner, run_from_vector, run_layout, run_to_vector,
                                          schema_step, start_execution, stop_execution)

DEFAULT_DECISION_PERIOD = 0.04  # s: the control rate of the controllers and predicates


class SchemaPolicy(LeafSystem):
    """Runs a schema's policy over predicate states; optionally learns it with the MMI.

    Args:
        spec: the schema (`dexter_drake.schema.SEARCHTRACK`, `REACHTOUCH`).
        learner: initial Q table and visit counts (e.g. a loaded policy's);
            None starts from scratch.
        params: learning/execution parameters.
        learn: apply Q-learning backups at decisions.
        explore: choose epsilon-greedily; defaults to `learn`.
        seed: the seed of every random draw (with the execution number and
            the decision number).
        period: decision period, s.
        name: system name; defaults to the schema's name.
    """

    def __init__(self, spec: SchemaSpec, learner: Learner | None = None,
                 params: LearningParams | None = None, *, learn: bool = False,
                 explore: bool | None = None, seed: int = 0,
                 period: float = DEFAULT_DECISION_PERIOD, name: str | None = None):
        super().__init__()
        self._spec = spec
        self._params = params or LearningParams()
        self._learn = learn
        self._explore = learn if explore is None else explore
        self._seed = int(seed)
        self._period = float(period)
        n = len(spec.components)
        self.set_name(name or spec.name)
        self._predicates = self.DeclareVectorInputPort("predicates", n)
        self._run = self.DeclareVectorInputPort("run", 1)
        initial = learner.copy() if learner is not None else new_learner(spec, self._params)
        self.learner_layout, self.run_layout = learner_layout(spec), run_layout(spec)
        self._learner_index = self.DeclareDiscreteState(learner_to_vector(initial, spec))
        self._run_index = self.DeclareDiscreteState(run_to_vector(idle_state(spec), spec))
        self._log_index = self.DeclareAbstractState(AbstractValue.Make(_ExecutionLog()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=self._period, offset_sec=0.0,
                                                    update=self._record)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=self._period, offset_sec=0.0,
                                                update=self._decide)
        run = {self.discrete_state_ticket(self._run_index)}
        self.DeclareVectorOutputPort("component_commands", n, self._calc_component_commands,
                                     prerequisites_of_calc=run)
        self.DeclareVectorOutputPort("action", 1, self._calc_action, prerequisites_of_calc=run)
        self.DeclareVectorOutputPort("predicate", 1, self._calc_predicate, prerequisites_of_calc=run)
        self.DeclareVectorOutputPort("outcome", 1, self._calc_outcome, prerequisites_of_calc=run)
        self.DeclareVectorOutputPort("mmi_reward", 1, self._calc_mmi_reward, prerequisites_of_calc=run)
        self.DeclareStateOutputPort("learner", self._learner_index)
        self.DeclareStateOutputPort("execution_state", self._run_index)
        self.DeclareAbstractOutputPort("run_state", lambda: AbstractValue.Make(RunState()),
                                       self._calc_run_state,
                                       prerequisites_of_calc={self.all_state_ticket()})

    @property
    def spec(self) -> SchemaSpec:
        return self._spec

    @property
    def params(self) -> LearningParams:
        return self._params

    @property
    def period(self) -> float:
        return self._period

    def learner(self, context) -> Learner:
        """The learner held in this system's context (a copy, unpacked from the discrete state)."""
        return learner_from_vector(self._vector(context, self._learner_index), self._spec)

    def run_state(self, context) -> RunState:
        """The execution state held in this system's context, with its history."""
        v = self._vector(context, self._run_index)
        log = context.get_abstract_state(self._log_index).get_value()
        run = run_from_vector(v, self._spec)
        history = log.transitions if log.episode == run.episode else ()
        if run.last is not None and run.last.episode == run.episode and not log.holds(run.last):
            history = history + (run.last,)
        return dataclasses.replace(run, history=history)

    def set_learner(self, context, learner: Learner) -> None:
        """Replaces the learner in `context` (e.g. carried over to a fresh context)."""
        context.SetDiscreteState(self._learner_index, learner_to_vector(learner, self._spec))

    @staticmethod
    def _vector(context, group) -> np.ndarray:
        return context.get_discrete_state(group).get_value()

    def _run_value(self, context, block: str) -> float:
        return self.run_layout.scalar(self._vector(context, self._run_index), block)

    def _observed(self, context) -> str:
        if not self._predicates.HasValue(context):
            return self._spec.initial_state
        return state_key(np.asarray(self._predicates.Eval(context), dtype=float))

    def _command(self, context) -> float:
        if not self._run.HasValue(context):
            return 1.0
        value = float(self._run.Eval(context)[0])
        return value if math.isfinite(value) else 0.0

    def _record(self, context, state):
        """Appends the last decision step (if new) to the execution's log."""
        if self._run_value(context, "last_defined") < 0.5:
            return EventStatus.DidNothing()
        log = context.get_abstract_state(self._log_index).get_value()
        if log.transitions and log.episode == self._run_value(context, "last_episode") \
                and log.transitions[-1].decision == self._run_value(context, "last_decision"):
            return EventStatus.DidNothing()  # already logged
        run = run_from_vector(self._vector(context, self._run_index), self._spec)
        kept = log.transitions if log.episode == run.last.episode else ()
        state.get_mutable_abstract_state(self._log_index).set_value(
            _ExecutionLog(run.last.episode, kept + (run.last,)))
        return EventStatus.Succeeded()

    def _decide(self, context, discrete_state):
        t = context.get_time()
        command = self._command(context)
        if (command > 0.0 and int(round(command)) == self._run_value(context, "episode")
                and self._run_value(context, "running") < 0.5):
            return EventStatus.DidNothing()  # this execution has ended; its outcome holds until a new one starts
        run = run_from_vector(self._vector(context, self._run_index), self._spec)
        if command <= 0.0:
            if run.running or run.outcome is not None:
                discrete_state.set_value(self._run_index,
                                         run_to_vector(stop_execution(self._spec, run, t), self._spec))
                return EventStatus.Succeeded()
            return EventStatus.DidNothing()
        episode = int(round(command))
        if episode != run.episode:
            run = start_execution(self._spec, episode, t)
        elif not run.running:
            return EventStatus.DidNothing()  # this execution has ended; its outcome holds until a new one starts
        learner = self.learner(context)
        new_run = schema_step(self._spec, learner, run, self._observed(context), t, self._params,
                              learn=self._learn, explore=self._explore, seed=self._seed)
        if new_run is run and episode == run.episode:
            return EventStatus.DidNothing()  # nothing happened: the state stays as it is
        discrete_state.set_value(self._run_index, run_to_vector(new_run, self._spec))
        if self._learn and new_run.last is not None:
            discrete_state.set_value(self._learner_index, learner_to_vector(learner, self._spec))
        return EventStatus.Succeeded()

    def _calc_component_commands(self, context, output) -> None:
        output.SetFromVector(self.run_layout.get(self._vector(context, self._run_index), "commands"))

    def _calc_action(self, context, output) -> None:
        output.SetAtIndex(0, self._run_value(context, "action"))

    def _calc_predicate(self, context, output) -> None:
        running = self._run_value(context, "running") > 0.5
        outcome = outcome_from_code(self._run_value(context, "outcome"))
        output.SetAtIndex(0, float(schema_predicate(running, outcome)))

    def _calc_outcome(self, context, output) -> None:
        output.SetAtIndex(0, self._run_value(context, "outcome"))

    def _calc_mmi_reward(self, context, output) -> None:
        output.SetAtIndex(0, self._run_value(context, "mmi_reward"))

    def _calc_run_state(self, context, output) -> None:
        output.set_value(self.run_state(context))


@dataclasses.dataclass(frozen=True)
class _ExecutionLog:
    """The decision steps of one execution (abstract state: a variable-length record log).

    Attributes:
        episode: the execution they belong to (0: none yet).
        transitions: its decision steps, in order.
    """

    episode: int = 0
    transitions: tuple[Transition, ...] = ()

    def __deepcopy__(self, memo) -> "_ExecutionLog":
        return self  # immutable: Drake copies abstract state at every unrestricted update

    def holds(self, step: Transition) -> bool:
        """Is `step` already the log's last entry?"""
        return (bool(self.transitions) and self.episode == step.episode
                and self.transitions[-1].decision == step.decision)


class ArmBinding(LeafSystem):
    """Resource binding for REACHTOUCH: runs c_reach ◁ c_touch on the arm that can reach.

    When REACHTOUCH first commands its reach or touch component, the binding
    latches the arm whose shoulder is nearest the triangulated target
    (`dexter_drake.schema.bind_arm`) and enables that side's reach and touch
    controllers only; it releases the binding when neither is commanded. Until
    bound nothing runs; p_reach and p_touch read "-" (no stimulus) when
    commanded with no target triangulated, X otherwise (not running yet).

    Inputs: `commands` (REACHTOUCH's component commands: [st, reach, touch]),
    `stereo` (the target's stereo sigma, `dexter_drake.perception` layout),
    `left_predicates`, `right_predicates` (2 each: p_reach, p_touch of that side).
    Outputs: `enables` (4: left reach, left touch, right reach, right touch),
    `predicates` (2: p_reach, p_touch of the bound side), `arm` (1: -1 none,
    0 left_arm, 1 right_arm). State: discrete [bound arm index, reachable].

    Args:
        shoulders: {"left_arm": p, "right_arm": p}, shoulder centres, m (world).
        reach_radius: how far from its shoulder an arm can put its palm, m.
        period: update period, s.
    """

    ARMS = ("left_arm", "right_arm")

    def __init__(self, shoulders, reach_radius: float, period: float = DEFAULT_DECISION_PERIOD):
        super().__init__()
        from dexter_drake import perception

        self.set_name("arm_binding")
        self._shoulders = {a: np.asarray(shoulders[a], dtype=float) for a in self.ARMS}
        self._radius = float(reach_radius)
        self._found, self._x = perception.STEREO_FOUND, perception.STEREO_X
        self._commands = self.DeclareVectorInputPort("commands", 3)
        self._stereo = self.DeclareVectorInputPort("stereo", perception.STEREO_SIZE)
        self._side = {a: self.DeclareVectorInputPort(f"{a.split('_')[0]}_predicates", 2) for a in self.ARMS}
        self._state = self.DeclareDiscreteState(np.array([-1.0, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=0.0, update=self._bind)
        ticket = {self.xd_ticket()}
        self.DeclareVectorOutputPort("enables", 4, self._calc_enables, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("predicates", 2, self._calc_predicates,
                                     prerequisites_of_calc={self.xd_ticket(), self.all_input_ports_ticket()})
        self.DeclareStateOutputPort("arm", self._state)

    def bound_arm(self, context) -> str:
        """"left_arm", "right_arm" or "" (not bound)."""
        index = int(context.get_discrete_state(self._state).get_value()[0])
        return self.ARMS[index] if index >= 0 else ""

    def _commanded(self, context) -> np.ndarray:
        c = np.asarray(self._commands.Eval(context), dtype=float)
        return np.nan_to_num(c, nan=0.0)[1:3] > 0.5

    def _bind(self, context, discrete_state):
        from dexter_drake.schema import bind_arm

        state = np.array(context.get_discrete_state(self._state).get_value(), copy=True)
        if not self._commanded(context).any():
            state[:] = [-1.0, 0.0]
        elif state[0] < 0:
            stereo = np.asarray(self._stereo.Eval(context), dtype=float)
            x = stereo[self._x]
            if stereo[self._found] > 0.5 and np.all(np.isfinite(x)):
                arm, reachable = bind_arm(x, self._shoulders, self._radius)
                state[:] = [float(self.ARMS.index(arm)), float(reachable)]
        discrete_state.set_value(self._state, state)

    def _calc_enables(self, context, output):
        index = int(context.get_discrete_state(self._state).get_value()[0])
        out = np.zeros(4)
        if index >= 0:
            commanded = self._commanded(context)
            out[2 * index:2 * index + 2] = commanded.astype(float)
        output.SetFromVector(out)

    def _calc_predicates(self, context, output):
        from dexter_drake.predicate import Predicate

        index = int(context.get_discrete_state(self._state).get_value()[0])
        if index >= 0:
            p = np.asarray(self._side[self.ARMS[index]].Eval(context), dtype=float)
            output.SetFromVector(np.where(np.isfinite(p), p, float(Predicate.UNKNOWN)))
            return
        commanded = self._commanded(context)
        stereo = np.asarray(self._stereo.Eval(context), dtype=float)
        if stereo[self._found] > 0.5:
            commanded[:] = False  # a target is in view: bound at the next update, until then X
        reach = Predicate.UNDEFINED if commanded[0] else Predicate.UNKNOWN
        touch = Predicate.UNDEFINED if commanded[1] else Predicate.UNKNOWN
        output.SetFromVector([float(reach), float(touch)])


class ApproachReference(LeafSystem):
    """REACHTOUCH's reach reference: the target, raised while the hand is far from it.

    c_reach descends its potential along a straight line from the grasp point
    to its reference. Aimed straight at an object on the table, the hand would
    sweep it sideways before any fingertip touched it. The reference is the
    triangulated target x raised by h(d) = offset + min(slope * d, rise), with d
    the horizontal distance from the grasp point to x: far away the hand
    travels above the object and comes down onto it as d shrinks. Within
    `latch` of the target the reference is held (discrete state), because the
    hand then occludes the object and its triangulated centroid drifts.

    Inputs: `stereo` (the target's stereo sigma), `palm_pose` (12, the grasp
    point), `enable` (1: the reach runs; when it does not, the latch is released).
    Outputs: `stereo` (same layout, x replaced by the reference; unchanged when
    not found); `latched` (1: the target is held, so the reach reads no new
    image). State: discrete [latched, x (3), gamma_x]: the latch holds the
    object's position, and the reference above it still follows h(d), so the
    hand keeps coming down as it centres over the object.

    Args:
        offset: height of the reference above x when over it, m.
        slope: rise per metre of horizontal distance.
        rise: the largest extra rise, m.
        latch: horizontal distance under which the reference is held, m.
        period: update period, s.
        top: aim at the top of the object, x raised by the radius of the
            sphere of its estimated volume gamma_x: a fingertip pressing down
            on a ball's top holds it against the table (the contact line to
            the table lies inside both friction cones), where one pressing on
            its side rolls it away. An object whose radius would exceed
            `max_radius` (m) is an extended surface (the table), whose x
            perception measures on the surface itself: no offset.
        shoulder, radius: the arm's shoulder centre (m, world) and reach: the
            reference is kept within `radius` of the shoulder, so an arm sent
            to a target beyond reach stretches towards it in the air and its
            reach quiesces there without contact (the paper's failure case),
            instead of sweeping its hand down onto the table.
    """

    def __init__(self, offset: float = 0.0, slope: float = 1.0, rise: float = 0.15, latch: float = 0.06,
                 period: float = DEFAULT_DECISION_PERIOD, name: str = "approach",
                 shoulder=None, radius: float = math.inf, top: bool = False, max_radius: float = 0.1):
        super().__init__()
        self._top, self._max_radius = bool(top), float(max_radius)
        from dexter_drake import perception

        self.set_name(name)
        self._shoulder = None if shoulder is None else np.asarray(shoulder, dtype=float)
        self._radius = float(radius)
        self._offset, self._slope, self._rise, self._latch = float(offset), float(slope), float(rise), float(latch)
        self._p = perception
        self._stereo = self.DeclareVectorInputPort("stereo", perception.STEREO_SIZE)
        self._palm = self.DeclareVectorInputPort("palm_pose", 12)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        self._state = self.DeclareDiscreteState(np.zeros(5))
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=0.0, update=self._update)
        self.DeclareVectorOutputPort("stereo", perception.STEREO_SIZE, self._calc_stereo)
        self.DeclareVectorOutputPort("latched", 1, lambda c, o: o.SetAtIndex(
            0, float(c.get_discrete_state(self._state).get_value()[0] > 0.5)),
            prerequisites_of_calc={self.xd_ticket()})

    def raised(self, target: np.ndarray, palm: np.ndarray, volume: float = 0.0) -> np.ndarray:
        """x raised by h(d), and with `top` by the object's radius (m, world)."""
        d = float(np.linalg.norm(np.asarray(palm[:2], float) - np.asarray(target[:2], float)))
        out = np.array(target, dtype=float, copy=True)
        beyond = self._shoulder is not None and float(np.linalg.norm(out - self._shoulder)) > self._radius
        radius = self._p.equivalent_radius(volume)
        if self._top and radius <= self._max_radius:
            out[2] += radius  # a compact object: its top; a larger one is a surface x lies on
        # Beyond reach the hand never gets over the target: a fixed, fully raised
        # reference (not one that moves with the hand) lets the reach settle.
        out[2] += self._offset + (self._rise if beyond else min(self._slope * d, self._rise))
        if beyond:
            r = out - self._shoulder
            out = self._shoulder + r * (self._radius / float(np.linalg.norm(r)))
        return out

    def _read(self, context):
        s = np.asarray(self._stereo.Eval(context), dtype=float)
        palm = np.asarray(self._palm.Eval(context), dtype=float)
        ok = bool(s[self._p.STEREO_FOUND] > 0.5 and np.all(np.isfinite(s)) and np.all(np.isfinite(palm[:3])))
        return s, palm, ok

    def _update(self, context, discrete_state):
        state = np.array(context.get_discrete_state(self._state).get_value(), copy=True)
        enabled = self._enable.HasValue(context) and float(self._enable.Eval(context)[0]) > 0.5
        s, palm, ok = self._read(context)
        if not enabled:
            state[:] = 0.0
        elif state[0] < 0.5 and ok:
            x = s[self._p.STEREO_X]
            if np.linalg.norm(palm[:2] - x[:2]) < self._latch:
                state[0], state[1:4], state[4] = 1.0, x, s[self._p.STEREO_VOLUME]
        discrete_state.set_value(self._state, state)

    def _calc_stereo(self, context, output):
        P = self._p
        state = context.get_discrete_state(self._state).get_value()
        s, palm, ok = self._read(context)
        out = np.array(s, copy=True) if np.all(np.isfinite(s)) else np.zeros(P.STEREO_SIZE)
        if state[0] > 0.5:
            out[P.STEREO_FOUND] = 1.0  # held: the hand hides the object now
            out[P.STEREO_X] = self.raised(state[1:4], palm[:3], state[4]) if np.all(np.isfinite(palm[:3])) \
                else state[1:4]
        elif ok:
            out[P.STEREO_X] = self.raised(s[P.STEREO_X], palm[:3], s[P.STEREO_VOLUME])
        output.SetFromVector(out)

