"""Controllers c(phi, sigma, tau) of the control basis as Drake systems, and their composition.

A controller is a `Controller` LeafSystem around a `ControlLaw`
(dexter_drake/control_laws.py): the law turns its feedback signal sigma and the
resource's kinematics (systems/kinematics.py) into a potential phi, its
gradient and the task Jacobian, and the system outputs the reference
increment delta_tau = -kappa J# grad phi (see `dexter_drake.control_basis`).
A controller is named by its parts, e.g. `reach(sigma=stereo.red, tau=right_arm)`,
and that name is the system's name.

Also here: `PrioritizedComposite` (c_inf ◁ c_sup with any number of levels)
and `ReferenceIntegrator` (integrates delta_tau into the position reference
sent to the motor units). Rates, offsets and gains come from the scenario's
`control:` block through the layer builders (diagrams/control.py); the
analysis-only models are in systems/analysis_models.py.

Every system here is templated on the scalar type (`@TemplateSystem.define`),
so closed loops built from them can be linearised with
`pydrake.systems.primitives.Linearize`.

Ports (all vectors):
    Controller inputs: `enable` (1; > 0.5 means running; unconnected: running)
        plus the law's inputs (`sigma`, poses, Jacobians).
    Controller outputs: `delta_tau` (n, rad), `phi` (1), `defined` (1: 1.0
        when sigma has a target stimulus and the controller runs, else 0.0),
        `task_jacobian` (m x n, row-major).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from dexter_drake import control_basis
from dexter_drake.control_laws import ControlLaw, all_finite, scalar_value

# Scalar types: double for simulation, AutoDiffXd for Linearize. Symbolic
# conversion is left out on purpose: the laws compare values (saturation,
# contact thresholds), so the polynomial analysis in dexter_drake.app.stability
# evaluates the laws on Expressions directly instead.
_SCALARS = [float, AutoDiffXd]


@dataclasses.dataclass
class _Result:
    defined: bool = False
    phi: object = 0.0
    delta: np.ndarray | None = None
    J: np.ndarray | None = None


@TemplateSystem.define("Controller_", T_list=_SCALARS)
def Controller_(T):

    class Impl(LeafSystem_[T]):
        """A primitive controller c(phi, sigma, tau) around a `ControlLaw`."""

        def _construct(self, law: ControlLaw, period: float, offset: float = 0.0,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._law = law
            self._period = period
            self._offset = offset
            self.set_name(law.name)
            self._enable = self.DeclareVectorInputPort("enable", 1)
            self._inputs = {name: self.DeclareVectorInputPort(name, size) for name, size in law.inputs.items()}
            if law.state_size:
                self._state = self.DeclareDiscreteState(law.initial_state())
                self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=offset,
                                                        update=self._update_law_state)
            else:
                self._state = None
            self._result = self.DeclareCacheEntry(
                description="law result",
                value_producer=ValueProducer(allocate=lambda: AbstractValue.Make(_Result()),
                                             calc=self._calc_result),
                prerequisites_of_calc={self.all_sources_ticket()})
            self.DeclareVectorOutputPort("delta_tau", law.n, self._calc_delta_tau)
            self.DeclareVectorOutputPort("phi", 1, self._calc_phi)
            self.DeclareVectorOutputPort("defined", 1, self._calc_defined)
            self.DeclareVectorOutputPort("task_jacobian", law.m * law.jacobian_columns,
                                         self._calc_task_jacobian)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._law, other._period, other._offset, converter=converter)

        @property
        def law(self) -> ControlLaw:
            return self._law

        @property
        def period(self) -> float:
            """The control period it was built with, s (its law's state updates at it)."""
            return self._period

        @property
        def offset(self) -> float:
            """Its update offset, s."""
            return self._offset

        @property
        def controller_name(self) -> str:
            """The name by parts, e.g. "reach(sigma=stereo.red, tau=right_arm)"."""
            return self._law.name

        def _running(self, context) -> bool:
            if not self._enable.HasValue(context):
                return True
            return scalar_value(self._enable.Eval(context)[0]) > 0.5

        def _read(self, context):
            u = {}
            for name, port in self._inputs.items():
                if not port.HasValue(context):
                    return None
                u[name] = np.asarray(port.Eval(context))
                if not all_finite(u[name]):
                    return None
            return u

        def _law_state(self, context):
            if self._state is None:
                return np.zeros(0)
            return np.asarray(context.get_discrete_state(self._state).CopyToVector())

        def _calc_result(self, context, abstract):
            law = self._law
            result = _Result(False, 0.0, np.zeros(law.n), np.zeros((law.m, law.jacobian_columns)))
            u = self._read(context) if self._running(context) else None
            if u is not None:
                defined, phi, grad, J = law.evaluate(u, self._law_state(context))
                if defined and all_finite(grad) and all_finite(J) and all_finite([phi]):
                    g = law.gains
                    delta = control_basis.controller_increment(J[:, :law.n], grad, g.gain, g.damping,
                                                               law.step_limit(u), g.per_joint,
                                                               law.increment_weights)
                    if all_finite(delta):
                        result = _Result(True, phi, delta, J)
            abstract.set_value(result)

        def _calc_delta_tau(self, context, output):
            output.SetFromVector(self._result.Eval(context).delta)

        def _calc_phi(self, context, output):
            output.SetAtIndex(0, self._result.Eval(context).phi)

        def _calc_defined(self, context, output):
            output.SetAtIndex(0, 1.0 if self._result.Eval(context).defined else 0.0)

        def _calc_task_jacobian(self, context, output):
            output.SetFromVector(np.asarray(self._result.Eval(context).J).ravel())

        def _update_law_state(self, context, discrete_state):
            u = self._read(context)
            state = self._law_state(context)
            if u is not None:
                state = self._law.update_state(u, state, self._running(context))
            discrete_state.set_value(self._state, state)

    return Impl


Controller = Controller_[None]


@dataclasses.dataclass(frozen=True)
class LevelSpec:
    """One level of a `PrioritizedComposite`.

    Attributes:
        name: input prefix (`{name}_delta_tau`, `{name}_task_jacobian`, `{name}_defined`).
        m: task dimension of that level's controller.
        columns: for each column of that controller's task Jacobian, its index
            in the composite's motor variables (so controllers on different
            resources, e.g. reach on the arm and touch on the hand, compose).
        delta_size: how many of those columns its increment covers (the first
            ones); None: all.
    """

    name: str
    m: int
    columns: tuple[int, ...]
    delta_size: int | None = None

    @property
    def n_delta(self) -> int:
        return len(self.columns) if self.delta_size is None else self.delta_size


@TemplateSystem.define("PrioritizedComposite_", T_list=_SCALARS)
def PrioritizedComposite_(T):

    class Impl(LeafSystem_[T]):
        """c_k ◁ ... ◁ c_1: levels[0] is the most superior (see control_basis.compose).

        Output `delta_tau` (n) over the composite's motor variables.
        """

        def _construct(self, n: int, levels: Sequence[LevelSpec], ratio: float = 1.0,
                       nullspace_damping: float = 1e-6, name: str | None = None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._args = (n, tuple(levels), ratio, nullspace_damping, name)
            self._n, self._levels, self._ratio, self._ns = n, list(levels), ratio, nullspace_damping
            if name:
                self.set_name(name)
            self._ports = []
            for lv in levels:
                k = len(lv.columns)
                self._ports.append((self.DeclareVectorInputPort(f"{lv.name}_delta_tau", lv.n_delta),
                                    self.DeclareVectorInputPort(f"{lv.name}_task_jacobian", lv.m * k),
                                    self.DeclareVectorInputPort(f"{lv.name}_defined", 1)))
            self.DeclareVectorOutputPort("delta_tau", n, self._calc_delta_tau)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._args, converter=converter)

        @property
        def ratio(self) -> float:
            """The bound |N delta_inf| <= ratio |delta_sup|."""
            return self._ratio

        @property
        def nullspace_damping(self) -> float:
            return self._ns

        def _calc_delta_tau(self, context, output):
            levels = []
            for lv, (pd, pj, pdef) in zip(self._levels, self._ports):
                k = len(lv.columns)
                d = np.asarray(pd.Eval(context))
                Jk = np.asarray(pj.Eval(context)).reshape(lv.m, k)
                delta = np.zeros(self._n, dtype=d.dtype)
                J = np.zeros((lv.m, self._n), dtype=Jk.dtype)
                delta[list(lv.columns[:lv.n_delta])] = d
                J[:, list(lv.columns)] = Jk
                defined = scalar_value(pdef.Eval(context)[0]) > 0.5 and all_finite(d) and all_finite(Jk)
                levels.append(control_basis.Level(delta, J, defined))
            output.SetFromVector(control_basis.compose(levels, self._ratio, self._ns))

    return Impl


PrioritizedComposite = PrioritizedComposite_[None]


@TemplateSystem.define("ReferenceIntegrator_", T_list=_SCALARS)
def ReferenceIntegrator_(T):

    class Impl(LeafSystem_[T]):
        """The reference sent to the motor units: q_ref[k+1] = q_ref[k] + delta_tau[k].

        Discrete state q_ref (rad), updated every control period, initialised
        from `position_measured` at Initialize, clamped to the joint limits and
        to `position_measured +- max_lead` (so pushing against a table does not
        wind the reference up). Inputs `delta_tau` (n), `position_measured`
        (n); output `position` (n) = q_ref (a state output port).
        """

        def _construct(self, n: int, period: float, lower=None, upper=None,
                       max_lead: float = 0.3, offset: float = 0.0, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._args = (n, period, lower, upper, max_lead, offset)
            self._lower = np.full(n, -np.inf) if lower is None else np.asarray(lower, dtype=float)
            self._upper = np.full(n, np.inf) if upper is None else np.asarray(upper, dtype=float)
            self._max_lead = max_lead
            self._delta = self.DeclareVectorInputPort("delta_tau", n)
            self._measured = self.DeclareVectorInputPort("position_measured", n)
            self._q = self.DeclareDiscreteState(n)
            self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=offset, update=self._integrate)
            self.DeclareInitializationDiscreteUpdateEvent(update=self._initialise)
            self.DeclareStateOutputPort("position", self._q)

        def set_reference(self, context, q) -> None:
            """Sets q_ref (rad) in this system's context, e.g. after moving the robot."""
            context.SetDiscreteState(np.asarray(q, dtype=float))

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._args, converter=converter)

        def _clamp(self, q, measured):
            out = np.array(q, copy=True)
            for i in range(len(out)):
                lo = max(self._lower[i], scalar_value(measured[i]) - self._max_lead)
                hi = min(self._upper[i], scalar_value(measured[i]) + self._max_lead)
                if scalar_value(out[i]) < lo:
                    out[i] = out[i] * 0.0 + lo
                elif scalar_value(out[i]) > hi:
                    out[i] = out[i] * 0.0 + hi
            return out

        def _initialise(self, context, discrete_state):
            measured = np.asarray(self._measured.Eval(context))
            if all_finite(measured):
                discrete_state.set_value(self._q, measured)

        def _integrate(self, context, discrete_state):
            q = np.asarray(context.get_discrete_state(self._q).CopyToVector())
            delta = np.asarray(self._delta.Eval(context))
            measured = np.asarray(self._measured.Eval(context))
            if not (all_finite(delta) and all_finite(measured)):
                return  # hold the reference: nothing non-finite reaches the motor units
            discrete_state.set_value(self._q, self._clamp(q + delta, measured))

    return Impl


ReferenceIntegrator = ReferenceIntegrator_[None]
