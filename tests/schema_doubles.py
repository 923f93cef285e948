"""Test doubles: small predicate-level worlds for SEARCHTRACK and REACHTOUCH.

These are NOT the robot. They encode, at the level of predicate symbols, how the
controllers of Fig. 2 respond to each action, with hidden variables (is the
stimulus in view, is the target within reach) drawn per execution. They exist so
that the learner can be unit-tested quickly; the real learning runs on the
simulated station (dexter_drake.diagrams.schema).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from dexter_drake.diagrams.schema_runs import SchemaExecutor
from dexter_drake.schema import REACHTOUCH, SEARCHTRACK
from dexter_drake.systems.schema_policy import SchemaPolicy


class SearchTrackWorldDouble:
    """(p_saccade p_track) under the three SEARCHTRACK actions.

    Args:
        p_visible: probability that the stimulus is in view at the start.
        p_appear: per-saccade probability that the stimulus comes into view.
        present: False models "no such object": it never appears.
    """

    def __init__(self, p_visible: float = 0.5, p_appear: float = 0.4, present: bool = True):
        self.p_visible, self.p_appear, self.present = p_visible, p_appear, present
        self.visible = False

    def reset(self, rng):
        self.visible = self.present and rng.random() < self.p_visible

    def sample(self, state, action, rng, dwell_timeout):
        name = SEARCHTRACK.actions[action].name
        sac, trk = state
        track_now = "0" if self.visible else "-"
        if name == "saccade":
            # Saccading alone moves the gaze; the stimulus may come into view, but p_track is X.
            if state != "0X":
                return "0X", 0.05
            if self.present and rng.random() < self.p_appear:
                self.visible = True
            return state, dwell_timeout
        if name == "track":
            if sac != "X" or trk == "X":
                return "X" + (trk if trk in "0-" else track_now), 0.05
            if trk == "0":
                return "X1", 1.0
            return state, dwell_timeout  # X-: nothing to track, nothing changes
        # saccade ◁ track: saccade runs in the null space of track.
        if sac != "0" or trk in "X1":
            return "0" + (trk if trk in "0-" else track_now), 0.05
        if trk == "-":
            if self.present and rng.random() < self.p_appear:
                self.visible = True
                return "00", 0.5
            return state, dwell_timeout
        return "01", 1.0


class ReachTouchWorldDouble:
    """(p_st p_reach p_touch) under the four REACHTOUCH actions.

    Args:
        p_visible: probability that the target is in view at the start.
        p_reachable: probability that the target is within reach.
        present: False models "no such object".
    """

    def __init__(self, p_visible: float = 0.5, p_reachable: float = 0.8, present: bool = True):
        self.p_visible, self.p_reachable, self.present = p_visible, p_reachable, present
        self.visible = self.reachable = False

    def reset(self, rng):
        self.visible = self.present and rng.random() < self.p_visible
        self.reachable = rng.random() < self.p_reachable

    def sample(self, state, action, rng, dwell_timeout):
        name = REACHTOUCH.actions[action].name
        st, reach, touch = state
        if name == "searchtrack":
            if st != "0" and st not in "1-":
                return "0XX", 0.05
            if st == "0":
                if not self.present:
                    return "-XX", 8.0
                self.visible = True
                return "1XX", 3.0
            return state, dwell_timeout
        if name == "touch":
            return ("XX-", 0.05) if state != "XX-" else (state, dwell_timeout)
        if name == "reach":
            if not self.visible:
                return ("X-X", 0.05) if state != "X-X" else (state, dwell_timeout)
            if reach != "0":
                return ("X0X", 0.05) if state != "X0X" else ("X1X", 2.0)
            return "X1X", 2.0
        # reach ◁ touch
        if not self.visible:
            return ("X--", 0.05) if state != "X--" else (state, dwell_timeout)
        if state in ("X0-",):
            return ("X00", 1.5) if self.reachable else ("X1-", 2.0)
        if state == "X00":
            return "X01", 0.5
        return "X0-", 0.05


class ModelWorldSystem:
    """Factory of a LeafSystem double that plays a predicate-level world in a Simulator.

    Input `action` (1: the schema's running action index, from SchemaPolicy);
    output `predicates` (n). On each tick (period s) it asks the world double
    for the next state when the action changes, and switches to it when its
    time comes. Abstract state holds (state, pending state, switch time, action).
    """

    @staticmethod
    def make(spec, world, seed: int, period: float = 0.04):
        from pydrake.common.value import AbstractValue
        from pydrake.systems.framework import LeafSystem

        from dexter_drake.qlearning import rng_stream

        class _World(LeafSystem):
            def __init__(self):
                super().__init__()
                self.set_name("predicate_world_double")
                self._action = self.DeclareVectorInputPort("action", 1)
                self._s = self.DeclareAbstractState(AbstractValue.Make(
                    (spec.initial_state, None, float("inf"), -1, 0)))
                self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=period, offset_sec=period / 2,
                                                            update=self._tick)
                self.DeclareVectorOutputPort("predicates", len(spec.components), self._out,
                                             prerequisites_of_calc={self.all_state_ticket()})

            def _tick(self, context, state):
                key, pending, when, action, n = context.get_abstract_state(0).get_value()
                a = int(round(self._action.Eval(context)[0]))
                t = context.get_time()
                if a < 0:
                    if action >= 0:
                        state.get_mutable_abstract_state(0).set_value(
                            (spec.initial_state, None, float("inf"), -1, n))
                    return
                if pending is not None and t >= when:
                    key, pending = pending, None
                if a != action or pending is None:
                    if action < 0:  # a new execution: new hidden placement
                        world.reset(rng_stream(seed, n, 0, 99))
                    nxt, dt = world.sample(key, a, rng_stream(seed, n, 0, 98), 2.0)
                    n += 1
                    pending, when = (nxt, t + dt) if nxt != key else (None, float("inf"))
                state.get_mutable_abstract_state(0).set_value((key, pending, when, a, n))

            def _out(self, context, output):
                from dexter_drake.predicate import parse_state
                key = context.get_abstract_state(0).get_value()[0]
                output.SetFromVector([float(p) for p in parse_state(key)])

        return _World()


def learning_on_a_double(spec, world, seed: int, *, log_learner: bool = False):
    """A learning SchemaPolicy of `spec` against `world` (a predicate-level double) in a Simulator.

    Returns (simulator, policy, executor, learner log or None); the log is a
    VectorLogSink on the policy's `learner` state port, sampled every second.
    """
    builder = DiagramBuilder()
    policy = builder.AddSystem(SchemaPolicy(spec, learn=True, seed=seed))
    double = builder.AddSystem(ModelWorldSystem.make(spec, world, seed))
    builder.Connect(policy.GetOutputPort("action"), double.get_input_port(0))
    builder.Connect(double.get_output_port(0), policy.GetInputPort("predicates"))
    builder.ExportInput(policy.GetInputPort("run"), "run")
    log = LogVectorOutput(policy.GetOutputPort("learner"), builder, 1.0) if log_learner else None
    diagram = builder.Build()
    simulator = Simulator(diagram)
    return simulator, policy, SchemaExecutor(simulator, policy, diagram.GetInputPort("run")), log
