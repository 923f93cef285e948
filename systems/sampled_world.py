"""The sampled world as a Drake LeafSystem: answers action requests with outcomes.

It implements the world side of the port contract documented in
`dexter_drake.systems.explorer`: it reads `action_request` = [request_id,
action] and, at its periodic poll, answers a request it has not answered yet by
drawing an `ActionOutcome` from `dexter_drake.sampled_world.SampledWorld` (success,
features measured before the action, stimuli present and the perceived context
after it). The outcome lives in abstract state and is exposed as
`action_outcome` (or, not `polled`, is that output, computed from the request). Every
draw comes from rng_stream(seed, trial, step, ...), so the outcome of a request depends
only on (seed, trial, request_id, action).
"""

from __future__ import annotations

import math

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem, NumericParameterIndex

from dexter_drake.sampled_world import ActionOutcome, SampledWorld

# Poll offsets within one action period, so that within a period the world
# answers, then the memories learn, then the explorer decides. (The sampled
# exploration Diagram has its memories poll at the world's offset: Drake applies a
# time's unrestricted updates, the world's answer, before its discrete ones.)
WORLD_OFFSET, MEMORY_OFFSET, EXPLORER_OFFSET = 0.0, 0.25, 0.5


def _no_outcome(world: SampledWorld, seed: int, trial: int) -> ActionOutcome:
    """The outcome before any request: what is perceived before action 0."""
    return ActionOutcome(-1, -1, False, (), world.defined(0), world.context(0, seed, trial))


class SampledWorldSystem(LeafSystem):
    """The paper's "realistic simulator" behind the explorer's port contract.

    Args:
        world: the generative model (scenario + calibration + behaviours).
        seed: the run's seed (the default of the `trial` parameter's first entry).
        trial: the trial index (second key of every random stream; the parameter's second entry).
        period: seconds between polls of `action_request` (one sampled action
            takes one period).
        polled: the world answers at its periodic poll (offset `WORLD_OFFSET`) into abstract
            state, keeping its last answer while a request names no action (an outside agent's
            `-1`). False: the outcome is computed from the request itself, a pure function of
            (seed, trial, request_id, action) that Drake caches until the request changes: no
            event and no state, for a program whose every request names an action (a request
            that names none is an error). Memories polling at `WORLD_OFFSET` see the same
            answers either way.

    Parameters: [seed, trial] (numeric), the random streams' first keys, so that one Diagram
    serves every trial of a run (`set_trial`).

    Ports:
        action_request (input, 2): [request_id, action index].
        action_outcome (output, abstract ActionOutcome): the latest answer.
    """

    def __init__(self, world: SampledWorld, seed: int, trial: int, period: float = 1.0, polled: bool = True):
        super().__init__()
        self._world = world
        self._keys = self.DeclareNumericParameter(BasicVector([float(seed), float(trial)]))
        self._request = self.DeclareVectorInputPort("action_request", BasicVector(2))
        self._outcome_index = None
        if not polled:
            self.DeclareAbstractOutputPort(
                "action_outcome", lambda: AbstractValue.Make(ActionOutcome(-1, -1, False, (), ())),
                self._calc_answer, prerequisites_of_calc={self._request.ticket(),
                                                          self.numeric_parameter_ticket(NumericParameterIndex(self._keys))})
            return
        self._outcome_index = self.DeclareAbstractState(
            AbstractValue.Make(_no_outcome(world, seed, trial)))
        self.DeclareStateOutputPort("action_outcome", self._outcome_index)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=period, offset_sec=WORLD_OFFSET,
                                                    update=self._answer)

    def set_trial(self, context, seed: int, trial: int) -> None:
        """Makes `context` (this system's) the start of trial `trial` of seed `seed`: its
        parameters and (polled) the outcome before any request."""
        context.get_mutable_numeric_parameter(self._keys).SetFromVector([float(seed), float(trial)])
        if self._outcome_index is not None:
            context.SetAbstractState(self._outcome_index, _no_outcome(self._world, int(seed), int(trial)))

    def _calc_answer(self, context, output):
        """The outcome of the request on the input (not polled)."""
        request_id, action = self._request.Eval(context).tolist()
        if not (math.isfinite(request_id) and math.isfinite(action) and 0 <= action <= len(self._world.behaviours)
                and request_id >= 0):
            raise ValueError(f"sampled world: request {request_id, action} names no action "
                             f"(actions 0 to {len(self._world.behaviours)}); an agent's needs the polled world")
        seed, trial = context.get_numeric_parameter(self._keys).get_value().tolist()
        output.set_value(self._world.outcome(int(request_id), int(action), int(seed), int(trial)))

    def _answer(self, context, state):
        request_id, action = self._request.Eval(context).tolist()
        if not (math.isfinite(request_id) and math.isfinite(action)):
            return EventStatus.DidNothing()
        request_id, action = int(request_id), int(action)
        answer = state.get_mutable_abstract_state(self._outcome_index)  # holds the outcome now
        if request_id <= answer.get_value().request_id or action < 0:
            return EventStatus.DidNothing()
        if action > len(self._world.behaviours):
            return EventStatus.Failed(self, f"action index {action} out of range")
        seed, trial = context.get_numeric_parameter(self._keys).get_value().tolist()
        answer.set_value(self._world.outcome(request_id, action, int(seed), int(trial)))
        return _SUCCEEDED


#: The event status of an answer given (a value: one object serves every event).
_SUCCEEDED = EventStatus.Succeeded()
