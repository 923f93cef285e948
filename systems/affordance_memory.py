"""Affordance memory as a Drake LeafSystem: one Gaussian model M(a) per system.

The model lives in abstract state and changes only in a periodic unrestricted
update event that fires after the world's poll (see the port contract in
`dexter_drake.systems.explorer`): when `action_outcome` carries a request id it
has not seen, and the outcome is of this memory's action and earned MMI
reward, the features are folded into the model (a failure changes nothing).
Whatever the action, it also evaluates the change that folding in the
currently perceived context would cause (the "surprise" check,
docs/interpretation.md).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from dexter_drake.affordance import GaussianAffordanceModel
from dexter_drake.predicate import Predicate
from dexter_drake.sampled_world import Outcome
from dexter_drake.systems.sampled_world import MEMORY_OFFSET

#: Layout of the `report` output read by the explorer.
(REPORT_OUTCOME_ID, REPORT_COUNT, REPORT_UPDATED, REPORT_CHANGE, REPORT_PREDICTED_DEFINED,
 REPORT_PREDICTED, REPORT_CONTEXT_P_DEFINED, REPORT_CONTEXT_P) = range(8)
REPORT_SIZE = 8


@dataclasses.dataclass
class MemoryState:
    """Abstract state of an AffordanceMemory.

    Attributes:
        model: the Gaussian affordance model.
        outcome_id: the last outcome request id processed (-1: none).
        updated: whether that outcome updated the model.
        defined: whether this action's features are defined now.
        predicted_change: Sigma-dot the perceived context would cause (NaN: undefined).
        context_p: p-value of the perceived context under the model (NaN: undefined).
    """

    model: GaussianAffordanceModel
    outcome_id: int = -1
    updated: bool = False
    defined: bool = True
    predicted_change: float = float("nan")
    context_p: float = float("nan")

    def __deepcopy__(self, memo) -> "MemoryState":
        # Never modified once in a Context (`_learn` builds a new one), so a clone shares it.
        return self


class AffordanceMemory(LeafSystem):
    """M(a_i) = Pr(f | r_mmi, a_i), learned from the world's outcomes.

    Args:
        action: index of this memory's action.
        model: the initial model (zero mean, unit variance; or one loaded
            from a saved memory).
        epsilon_m: quiescence threshold for the `predicate` output.
        min_samples: samples needed before the predicate can be 1.
        period: the poll period, s (one action period).
        surprise: which surprise check the explorer reads ("likelihood",
            "change" or "none", `exploration.SURPRISES`): only that one is
            evaluated on the perceived context (the others report undefined).

    Ports:
        action_outcome (input, abstract Outcome).
        change_scale (input, 1, optional): what the change is divided by for
            the predicate (the explorer's `normaliser`); unconnected: 1.
        mean (output, d), covariance (output, d*d, row-major),
        variance_magnitude (output, 1), variance_change (output, 1; 0 before
        any update), predicate (output, 1: X=-2, "-"=-1, 0, 1),
        report (output, 8: [outcome_id, count, updated (0/1), change,
        predicted_defined (0/1), predicted_change, context_p_defined (0/1),
        context_p]; no NaN leaves the system: an undefined value is 0 with
        its flag 0), model (output, abstract GaussianAffordanceModel: the
        current model, a snapshot never modified afterwards; read by reward
        families that compare the model before and after an update).
    """

    def __init__(self, action: int, model: GaussianAffordanceModel, epsilon_m: float = 0.1,
                 min_samples: int = 2, period: float = 1.0, surprise: str | None = None):
        super().__init__()
        self._surprise = surprise
        self._action = int(action)
        self._epsilon_m = float(epsilon_m)
        self._min_samples = int(min_samples)
        d = model.dim
        self._outcome = self.DeclareAbstractInputPort("action_outcome", AbstractValue.Make(
            Outcome(-1, -1, False, (), ())))
        self._scale = self.DeclareVectorInputPort("change_scale", BasicVector(1))
        self._state = self.DeclareAbstractState(AbstractValue.Make(MemoryState(model.copy())))
        self.DeclareVectorOutputPort("mean", d, self._calc_mean)
        self.DeclareVectorOutputPort("covariance", d * d, self._calc_covariance)
        self.DeclareVectorOutputPort("variance_magnitude", 1, self._calc_magnitude)
        self.DeclareVectorOutputPort("variance_change", 1, self._calc_change)
        self.DeclareVectorOutputPort("predicate", 1, self._calc_predicate)
        self.DeclareVectorOutputPort("report", REPORT_SIZE, self._calc_report,
                                     prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclareAbstractOutputPort("model", lambda: AbstractValue.Make(model.copy()),
                                       self._calc_model,
                                       prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=period, offset_sec=MEMORY_OFFSET,
                                                    update=self._learn)

    def memory(self, context) -> MemoryState:
        """The memory held in `context` (read-only use)."""
        return context.get_abstract_state(self._state).get_value()

    def _learn(self, context, state):
        outcome: Outcome = self._outcome.Eval(context)
        old = self.memory(context)
        if outcome.request_id <= old.outcome_id:
            return EventStatus.DidNothing()
        new = MemoryState(old.model.copy(), outcome.request_id)
        new.defined = bool(outcome.defined[self._action]) if len(outcome.defined) > self._action else True
        if outcome.action == self._action and outcome.success:
            f = np.asarray(outcome.features, float)
            if f.shape == (new.model.dim,) and np.all(np.isfinite(f)):
                new.model.update(f)
                new.updated = True
        if len(outcome.context) > self._action:
            context = outcome.context[self._action, :new.model.dim]
            if self._surprise in (None, "change"):
                new.predicted_change = new.model.predicted_change(context)
            if self._surprise in (None, "likelihood"):
                new.context_p = new.model.context_p_value(context)
        state.get_mutable_abstract_state(self._state).set_value(new)
        return EventStatus.Succeeded()

    def _calc_model(self, context, output):
        output.set_value(self.memory(context).model)  # the state's model is replaced, never mutated

    def _calc_mean(self, context, output):
        output.SetFromVector(self.memory(context).model.mean())

    def _calc_covariance(self, context, output):
        output.SetFromVector(self.memory(context).model.covariance().reshape(-1))

    def _calc_magnitude(self, context, output):
        output.SetAtIndex(0, self.memory(context).model.magnitude)

    def _calc_change(self, context, output):
        c = self.memory(context).model.change
        output.SetAtIndex(0, c if math.isfinite(c) else 0.0)

    def _calc_predicate(self, context, output):
        m = self.memory(context)
        if m.model.count == 0:
            p = Predicate.UNKNOWN
        elif not m.defined:
            p = Predicate.UNDEFINED
        elif m.model.count < self._min_samples or not math.isfinite(m.model.change):
            p = Predicate.TRANSIENT
        else:
            scale = 1.0
            if self._scale.HasValue(context):
                s = float(self._scale.Eval(context)[0])
                scale = s if math.isfinite(s) and s > 0.0 else 1.0
            p = Predicate.QUIESCENT if abs(m.model.change) / scale <= self._epsilon_m else Predicate.TRANSIENT
        output.SetAtIndex(0, float(p))

    def _calc_report(self, context, output):
        m = self.memory(context)
        updated = m.updated and math.isfinite(m.model.change)
        predicted = math.isfinite(m.predicted_change)
        p = math.isfinite(m.context_p)
        output.SetFromVector([m.outcome_id, m.model.count, float(updated),
                              m.model.change if updated else 0.0, float(predicted),
                              m.predicted_change if predicted else 0.0, float(p),
                              m.context_p if p else 0.0])
