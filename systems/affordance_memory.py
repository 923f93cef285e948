"""Affordance memory as a Drake LeafSystem: one Gaussian model M(a) per system.

The model's sufficient statistics (count, mean, scatter, magnitude, change) and
what the memory saw last are numeric discrete state, laid out by
`dexter_drake.affordance.memory_layout`, and change only in a periodic discrete
update event that fires after the world's poll (see the port contract in
`dexter_drake.systems.explorer`): when `action_outcome` carries a request id it
has not seen, and the outcome is of this memory's action and earned MMI
reward, the features are folded into the model (a failure changes nothing).
Whatever the action, it also evaluates the change that folding in the
currently perceived context would cause (the "surprise" check,
docs/interpretation.md). The `memory_state` output port is that vector, so a
`VectorLogSink` records the learning and a copied Context replays it. The
explorer's `report` is a second discrete group, written in the same event from
the first (`_report_of`): a state output port, so that reading it at every step
runs no Python computation.

The `predicate` output is p(Sigma-dot) of Eq. 3 as the exploration program
tests it: the one quiescence detector (normalised, filtered, with its hold)
lives in the program (`dexter_drake.exploration.explore_step`), which exposes
it per model (`ModelExplorer` output `quiescence_<i>`); the memory reads it on
its `quiescence` input rather than testing its raw change a second way.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from dexter_drake.affordance import (GaussianAffordanceModel, MemoryState, memory_from_vector,
                                     memory_layout, memory_to_vector, model_into_vector, model_size)
from dexter_drake.predicate import STATE_SIZE, Predicate, predicate_of
from dexter_drake.sampled_world import ActionOutcome
from dexter_drake.systems.sampled_world import MEMORY_OFFSET

#: Layout of the `report` output read by the explorer.
(REPORT_OUTCOME_ID, REPORT_COUNT, REPORT_UPDATED, REPORT_CHANGE, REPORT_PREDICTED_DEFINED,
 REPORT_PREDICTED, REPORT_CONTEXT_P_DEFINED, REPORT_CONTEXT_P) = range(8)
REPORT_SIZE = 8


class AffordanceMemory(LeafSystem):
    """M(a_i) = Pr(f | r_mmi, a_i), learned from the world's outcomes.

    Args:
        action: index of this memory's action.
        model: the initial model (zero mean, unit variance; or one loaded
            from a saved memory); its `ModelConfig` is a parameter.
        period: the poll period, s (one action period).
        surprise: which surprise check the explorer reads ("likelihood",
            "change" or "none", `exploration.SURPRISES`): only that one is
            evaluated on the perceived context (the others report undefined);
            None: both.
        offset: the poll's offset in the period, s (default `MEMORY_OFFSET`, after the
            world's poll). A world whose answer is an unrestricted update may poll at the
            same time: Drake applies a time's unrestricted updates before it computes its
            discrete ones, so the memory then learns from the answer just given.

    Ports:
        action_outcome (input, abstract ActionOutcome).
        quiescence (input, `predicate.STATE_SIZE`, optional): the program's
            quiescence-detector state for this model (`ModelExplorer` output
            `quiescence_<i>`); unconnected, no program tests the model and
            the predicate is X.
        mean (output, d), covariance (output, d*d, row-major),
        variance_magnitude (output, 1), variance_change (output, 1; 0 before
        any update), predicate (output, 1: X=-2, "-"=-1, 0, 1: the
        detector's predicate, "-" while the features are undefined now),
        report (state output, 8: [outcome_id, count, updated (0/1), change,
        predicted_defined (0/1), predicted_change, context_p_defined (0/1),
        context_p], the second discrete group; no NaN leaves the system: an
        undefined value is 0 with its flag 0), model (output, abstract GaussianAffordanceModel: the
        current model, unpacked from the state; read by reward families that
        compare the model before and after an update), memory_state (state
        output: the first discrete group, `affordance.memory_layout(d)`).
    """

    def __init__(self, action: int, model: GaussianAffordanceModel, period: float = 1.0,
                 surprise: str | None = None, offset: float = MEMORY_OFFSET):
        super().__init__()
        self._surprise = surprise
        self._action = int(action)
        self._dim, self._config = model.dim, model.config
        self.layout = memory_layout(model.dim)
        d = model.dim
        L = self.layout
        self._model_end = model_size(d)
        self._at_outcome = L.offset("outcome_id")
        if [b for b, _ in L.blocks][-7:] != ["outcome_id", "updated", "defined", "predicted_defined",
                                             "predicted_change", "context_p_defined", "context_p"]:
            raise AssertionError("memory_layout: what the memory saw is no longer its last seven blocks")
        # The report's entries, read from the state vector at once (updated and change fixed after).
        self._report_from = np.array([L.offset(b) for b in (
            "outcome_id", "count", "updated", "change", "predicted_defined", "predicted_change",
            "context_p_defined", "context_p")])
        self._change_defined = L.offset("change_defined")
        self._known: tuple[bytes, GaussianAffordanceModel] | None = None
        self._outcome = self.DeclareAbstractInputPort("action_outcome", AbstractValue.Make(
            ActionOutcome(-1, -1, False, (), ())))
        self._quiescence = self.DeclareVectorInputPort("quiescence", BasicVector(STATE_SIZE))
        initial = memory_to_vector(MemoryState(model.copy()))
        self._state = self.DeclareDiscreteState(initial)
        # The report, kept as a second discrete group written with the first (`_report_of`), so
        # that the explorer reads it without a Python computation (it reads all n at every step).
        self._report_state = self.DeclareDiscreteState(self._report_of(initial))
        ticket = {self.discrete_state_ticket(self._state)}
        self.DeclareVectorOutputPort("mean", d, self._calc_mean, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("covariance", d * d, self._calc_covariance,
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("variance_magnitude", 1, self._calc_magnitude,
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("variance_change", 1, self._calc_change,
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("predicate", 1, self._calc_predicate,
                                     prerequisites_of_calc={self.discrete_state_ticket(self._state),
                                                            self._quiescence.ticket()})
        self.DeclareStateOutputPort("report", self._report_state)
        self.DeclareAbstractOutputPort("model", lambda: AbstractValue.Make(model.copy()),
                                       self._calc_model, prerequisites_of_calc=ticket)
        self.DeclareStateOutputPort("memory_state", self._state)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=offset, update=self._learn)

    def memory(self, context) -> MemoryState:
        """The memory held in `context` (a copy, unpacked from the discrete state)."""
        return memory_from_vector(context.get_discrete_state(self._state).get_value(), self._dim,
                                  self._config)

    def set_memory(self, context, memory: MemoryState) -> None:
        """Writes `memory` into `context` (e.g. a loaded model into a fresh context)."""
        if memory.model.dim != self._dim or memory.model.config != self._config:
            raise ValueError("the memory's model has another dimension or configuration")
        v = memory_to_vector(memory)
        context.SetDiscreteState(self._state, v)
        context.SetDiscreteState(self._report_state, self._report_of(v))

    def _value(self, context, block: str) -> float:
        return self.layout.scalar(context.get_discrete_state(self._state).get_value(), block)

    def _model(self, v: np.ndarray) -> GaussianAffordanceModel:
        """The model held in state vector `v` (not to be changed: copy it first). Unpacked
        once per distinct state: the last one is kept, keyed by its numbers' bytes."""
        key = v[:self._model_end].tobytes()
        known = self._known
        if known is None or known[0] != key:
            known = self._known = (key, memory_from_vector(v, self._dim, self._config).model)
        return known[1]

    def _learn(self, context, discrete_state):
        outcome: ActionOutcome = self._outcome.Eval(context)
        out = discrete_state.get_mutable_value(self._state)  # holds the state now: read, then written
        if outcome.request_id <= int(out[self._at_outcome]):
            return _DID_NOTHING
        model = self._model(out)
        updated = False
        if outcome.action == self._action and outcome.success:
            f = outcome.features
            if len(f) == model.dim and (math.isfinite(sum(f)) or all(map(math.isfinite, f))):
                # `_model`'s own object, changed in place: it is keyed by the new state below.
                model.update(np.asarray(f, float))
                updated = True
                model_into_vector(out, model)
                self._known = (out[:self._model_end].tobytes(), model)
        defined = bool(outcome.defined[self._action]) if len(outcome.defined) > self._action else True
        predicted, p = math.nan, math.nan
        if len(outcome.context) > self._action:
            perceived = outcome.context[self._action, :model.dim]
            if self._surprise in (None, "change"):
                predicted = model.predicted_change(perceived)
            if self._surprise in (None, "likelihood"):
                p = model.context_p_value(perceived)
        # What the memory saw, the blocks after the model in memory_layout's order (an undefined
        # value is 0 with its flag 0): outcome_id, updated, defined, predicted_defined,
        # predicted_change, context_p_defined, context_p.
        has_predicted, has_p = math.isfinite(predicted), math.isfinite(p)
        out[self._model_end:] = (outcome.request_id, float(updated), float(defined), float(has_predicted),
                                 predicted if has_predicted else 0.0, float(has_p), p if has_p else 0.0)
        discrete_state.set_value(self._report_state, self._report_of(out))
        return _SUCCEEDED

    def _calc_model(self, context, output):
        output.set_value(self.memory(context).model)  # a fresh copy each time

    def _calc_mean(self, context, output):
        output.SetFromVector(self.memory(context).model.mean())

    def _calc_covariance(self, context, output):
        output.SetFromVector(self.memory(context).model.covariance().reshape(-1))

    def _calc_magnitude(self, context, output):
        output.SetAtIndex(0, self._value(context, "magnitude"))

    def _calc_change(self, context, output):
        defined = self._value(context, "change_defined") > 0.5
        output.SetAtIndex(0, self._value(context, "change") if defined else 0.0)

    def _calc_predicate(self, context, output):
        if not self._quiescence.HasValue(context):
            p = Predicate.UNKNOWN
        elif self._value(context, "defined") < 0.5:
            p = Predicate.UNDEFINED
        else:
            p = predicate_of(np.asarray(self._quiescence.Eval(context), dtype=float))
        output.SetAtIndex(0, float(p))

    def _report_of(self, v: np.ndarray) -> np.ndarray:
        """The `report` of memory state vector `v` (the report's layout, REPORT_*): "updated"
        only when the change is defined, and the change 0 unless updated."""
        report = v[self._report_from]
        updated = report[REPORT_UPDATED] > 0.5 and v[self._change_defined] > 0.5
        report[REPORT_UPDATED] = float(updated)
        if not updated:
            report[REPORT_CHANGE] = 0.0
        return report


#: The event status of an update that ran (a value: one object serves every event).
_SUCCEEDED, _DID_NOTHING = EventStatus.Succeeded(), EventStatus.DidNothing()
