"""The world on the simulated robot, behind the explorer's port contract.

`RobotWorld` is the robot's side of the contract documented in
`dexter_drake.systems.explorer`: it reads `action_request` = [request_id,
action], starts the chosen schema on the station, reads the features from
sigma immediately before the start, watches the schema's run state until the
physics ends it, asks the scenario director for the next scene, and emits
`action_outcome` (a `dexter_drake.sampled_world.ActionOutcome`, as the sampled world
does). The cycle is `dexter_drake.robot_world.world_step`, called in a
periodic unrestricted update event; its state is abstract state, so a Context
is the whole truth.

Two helpers wire sigma:

* `SigmaSelector` passes one colour's perception (left/right blobs, stereo) to
  the schema layer: the paper's schemas are parameterised by the visual sigma
  they respond to ("REACHTOUCH(red)"), so one control layer serves every
  colour and the world selects which.
* `SigmaRows` reads every colour's perception and lays out, per behaviour,
  [defined, f] (`dexter_drake.robot_world.sigma_rows`): the features each
  behaviour would measure now. No NaN leaves either system.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from dexter_drake import perception as P
from dexter_drake import robot_world as W
from dexter_drake.schema_learning import RunState

#: The world polls at the schemas' decision rate, s.
WORLD_PERIOD = 0.04


def _finite_or_zero(v) -> np.ndarray:
    v = np.asarray(v, float)
    return np.where(np.isfinite(v), v, 0.0)


class SigmaSelector(LeafSystem):
    """Routes the selected colour's sigma to the schema layer.

    Args:
        colours: the colour classes, in `colour_index` order.

    Ports:
        colour_index (input, 1): which colour (clamped into range; NaN -> 0).
        <colour>_left_blob, <colour>_right_blob (inputs, BLOB_SIZE),
        <colour>_stereo (input, STEREO_SIZE): each colour's perception.
        left_blob, right_blob, stereo (outputs): the selected colour's, with
        non-finite entries zeroed (found = 0 then reads "no stimulus").
    """

    def __init__(self, colours):
        super().__init__()
        self._colours = tuple(colours)
        self._index = self.DeclareVectorInputPort("colour_index", 1)
        self._in = {}
        for c in self._colours:
            for name, size in (("left_blob", P.BLOB_SIZE), ("right_blob", P.BLOB_SIZE),
                               ("stereo", P.STEREO_SIZE)):
                self._in[(c, name)] = self.DeclareVectorInputPort(f"{c}_{name}", size)
        for name, size in (("left_blob", P.BLOB_SIZE), ("right_blob", P.BLOB_SIZE),
                           ("stereo", P.STEREO_SIZE)):
            self.DeclareVectorOutputPort(name, size, lambda ctx, out, n=name: self._calc_selected(ctx, out, n))

    @property
    def colours(self) -> tuple[str, ...]:
        return self._colours

    def _selected(self, context) -> str:
        i = float(self._index.Eval(context)[0])
        i = int(round(i)) if np.isfinite(i) else 0
        return self._colours[min(max(i, 0), len(self._colours) - 1)]

    def _calc_selected(self, context, output, name: str) -> None:
        v = _finite_or_zero(self._in[(self._selected(context), name)].Eval(context))
        output.SetFromVector(v)


class SigmaRows(LeafSystem):
    """Per behaviour, [defined, f] from its colour's sigma now.

    Args:
        behaviours: `dexter_drake.robot_world.Behaviours`.

    Ports:
        <colour>_left_blob (input, BLOB_SIZE), <colour>_stereo (input, STEREO_SIZE).
        sigma_rows (output, n * ROW): `dexter_drake.robot_world.sigma_rows`.
    """

    def __init__(self, behaviours: W.Behaviours):
        super().__init__()
        self._b = behaviours
        self._blob = {c: self.DeclareVectorInputPort(f"{c}_left_blob", P.BLOB_SIZE) for c in behaviours.colours}
        self._stereo = {c: self.DeclareVectorInputPort(f"{c}_stereo", P.STEREO_SIZE) for c in behaviours.colours}
        self.DeclareVectorOutputPort("sigma_rows", len(behaviours.names) * W.ROW, self._calc_rows)

    def _calc_rows(self, context, output) -> None:
        blobs = {c: np.asarray(p.Eval(context)) for c, p in self._blob.items()}
        stereos = {c: np.asarray(p.Eval(context)) for c, p in self._stereo.items()}
        output.SetFromVector(W.sigma_rows(self._b, blobs, stereos).reshape(-1))


def _run_view(run: RunState | None) -> W.RunView:
    if run is None:
        return W.RunView(0, False, False, 0.0)
    return W.RunView(int(run.episode), bool(run.running),
                     (not run.running) and run.outcome is not None, float(run.mmi_reward))


class RobotWorld(LeafSystem):
    """Runs the explorer's chosen behaviours as schemas on the simulated station.

    Args:
        behaviours: the behaviours (NOOP is index len(names)).
        params: timing (settle and its perception gap, NOOP duration, schema limits).
        period: poll period, s.

    Ports:
        action_request (input, 2): the explorer's [request_id, action].
        sigma_rows (input, n * ROW): from `SigmaRows`.
        scene_applied (input, 1): the director's last applied scene step.
        <schema>_run_state (inputs, abstract RunState): each top-level schema's.
        action_outcome (output, abstract ActionOutcome): the last answer.
        <schema>_run (outputs, 1): each top-level schema's `run` command.
        colour_index (output, 1): to `SigmaSelector`.
        scene_request (output, 1): the scene step wanted of the director.
        phase (output, 1): `dexter_drake.robot_world.Phase` (for loggers).
        latched_<k> (inputs, 1 each, k < `latches`): the approach references'
            latches (unconnected: not latched).
        perception_active (output, 1): 1.0 while anything reads perception's
            output (`dexter_drake.robot_world.perception_needed`), for a gated
            `StereoPerception`: rendering two colour images costs about 20 ms
            each on Mesa's software rasteriser, a third of a robot trial's CPU.
    """

    def __init__(self, behaviours: W.Behaviours, params: W.WorldParams | None = None,
                 period: float = WORLD_PERIOD, latches: int = 0):
        super().__init__()
        self._b = behaviours
        self._params = params or W.WorldParams()
        n = len(behaviours.names)
        self._request = self.DeclareVectorInputPort("action_request", 2)
        self._rows = self.DeclareVectorInputPort("sigma_rows", n * W.ROW)
        self._applied = self.DeclareVectorInputPort("scene_applied", 1)
        self._runs = [self.DeclareAbstractInputPort(f"{s}_run_state", AbstractValue.Make(RunState()))
                      for s in behaviours.schemas]
        self._state = self.DeclareAbstractState(AbstractValue.Make(W.initial_state(behaviours)))
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareAbstractOutputPort("action_outcome", lambda: AbstractValue.Make(
            W.initial_state(behaviours).outcome), self._calc_outcome, prerequisites_of_calc=ticket)
        for k, s in enumerate(behaviours.schemas):
            self.DeclareVectorOutputPort(f"{s}_run", 1, lambda c, o, k=k: o.SetAtIndex(0, self._commands(c).run[k]),
                                         prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("colour_index", 1, lambda c, o: o.SetAtIndex(0, self._commands(c).colour),
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("scene_request", 1,
                                     lambda c, o: o.SetAtIndex(0, self._commands(c).scene_request),
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("phase", 1, lambda c, o: o.SetAtIndex(0, float(self.world_state(c).phase)),
                                     prerequisites_of_calc=ticket)
        self._latched = [self.DeclareVectorInputPort(f"latched_{k}", 1) for k in range(latches)]
        self.DeclareVectorOutputPort("perception_active", 1, self._calc_perception_active)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=period, offset_sec=0.0, update=self._tick)

    @property
    def behaviours(self) -> W.Behaviours:
        return self._b

    @property
    def params(self) -> W.WorldParams:
        return self._params

    def run_port(self, schema: str):
        return self.GetOutputPort(f"{schema}_run")

    def run_state_port(self, schema: str):
        return self._runs[self._b.schemas.index(schema)]

    def world_state(self, context) -> W.WorldState:
        """The world's state held in `context` (read-only use)."""
        return context.get_abstract_state(self._state).get_value()

    def _commands(self, context) -> W.Commands:
        return W.commands(self._b, self.world_state(context))

    def _tick(self, context, state):
        s = self.world_state(context)
        request = self._request.Eval(context) if self._request.HasValue(context) else [np.nan, np.nan]
        applied = float(self._applied.Eval(context)[0])
        rows = np.asarray(self._rows.Eval(context))
        runs = [_run_view(p.Eval(context) if p.HasValue(context) else None) for p in self._runs]
        new = W.world_step(self._b, self._params, s, context.get_time(), request, rows,
                           int(applied) if np.isfinite(applied) else -1, runs)
        if new is None:
            return EventStatus.DidNothing()
        state.get_mutable_abstract_state(self._state).set_value(new)
        return EventStatus.Succeeded()

    def _calc_perception_active(self, context, output) -> None:
        latched = any(p.HasValue(context) and p.Eval(context)[0] > 0.5 for p in self._latched)
        s = self.world_state(context)
        output.SetAtIndex(0, float(W.perception_needed(s.phase, latched, context.get_time() - s.t0,
                                                       self._params.perception_gap)))

    def _calc_outcome(self, context, output) -> None:
        output.set_value(self.world_state(context).outcome)
