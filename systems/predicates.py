"""The predicate evaluator p(phi, phi-dot) of a controller, as a Drake system.

Paper Eq. (1): X when the controller is not running, "-" when its sigma has no
target stimulus, 0 while |phi-dot| > epsilon_phi, 1 at quiescence. This system
is a thin wrapper around the project's one quiescence detector
(`dexter_drake.predicate.quiescence_step`): phi-dot is the low-pass filtered
finite difference of phi at the control rate, and the transition to 1 needs
|phi-dot| <= epsilon for a `hold` stretch, so the predicate does not chatter.
The affordance models use the same detector on their variance.
"""

from __future__ import annotations

import math

from pydrake.systems.framework import LeafSystem

from dexter_drake import predicate
from dexter_drake.predicate import Predicate, QuiescenceConfig

DEFAULT_PREDICATE_PERIOD = 0.04  # s: the control rate


class PredicateEvaluator(LeafSystem):
    """p(phi, phi-dot) in {X, -, 0, 1} for one controller.

    Inputs: `phi` (1), `defined` (1; > 0.5 when sigma has a target stimulus),
    `enable` (1; > 0.5 when the controller runs; unconnected: running).
    Outputs: `predicate` (1; the `Predicate` value: X=-2, "-"=-1, 0, 1) and
    `phi_dot` (1; the filtered rate, 0 while undefined). The detector state
    (a 5-vector, see `dexter_drake.predicate`) is discrete state, updated
    every `period` seconds, and exposed as `detector_state`.

    Args:
        name: the controller's name; the system is named "p[<name>]".
        config: epsilon_phi (phi units per second), filter time constant and
            hold/release times (s).
        period: update period, s.
        offset: update time offset, s.
    """

    def __init__(self, name: str, config: QuiescenceConfig, period: float = DEFAULT_PREDICATE_PERIOD,
                 offset: float = 0.0):
        super().__init__()
        self.set_name(f"p[{name}]")
        self._config = config
        self._period = period
        self._phi = self.DeclareVectorInputPort("phi", 1)
        self._defined = self.DeclareVectorInputPort("defined", 1)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        self._state = self.DeclareDiscreteState(predicate.initial_state())
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=offset, update=self._update)
        self.DeclareVectorOutputPort("predicate", 1, self._calc_predicate,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("phi_dot", 1, self._calc_phi_dot,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareStateOutputPort("detector_state", self._state)

    @property
    def config(self) -> QuiescenceConfig:
        return self._config

    def predicate(self, context) -> Predicate:
        """The predicate held in this system's context."""
        return predicate.predicate_of(context.get_discrete_state(self._state).get_value())

    def _update(self, context, discrete_state):
        # phi is read only when the detector uses it: an idle controller's phi (its
        # kinematics and pseudo-inverse) is not computed at all.
        running = (not self._enable.HasValue(context)) or self._enable.Eval(context)[0] > 0.5
        defined = running and self._defined.HasValue(context) and self._defined.Eval(context)[0] > 0.5
        phi = float(self._phi.Eval(context)[0]) if defined and self._phi.HasValue(context) else math.nan
        state = context.get_discrete_state(self._state).get_value()
        new = predicate.quiescence_step(state, phi, self._period, self._config,
                                        running=running, defined=defined)
        discrete_state.set_value(self._state, new)

    def _calc_predicate(self, context, output):
        output.SetAtIndex(0, float(self.predicate(context)))

    def _calc_phi_dot(self, context, output):
        rate = predicate.filtered_rate(context.get_discrete_state(self._state).get_value())
        output.SetAtIndex(0, rate if math.isfinite(rate) else 0.0)
