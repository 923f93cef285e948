"""The control basis's linear algebra: controller law and prioritised composition.

Hart (2009, Sec. II-1) builds every primitive action c(phi, sigma, tau) as greedy
descent on a potential phi: the reference increment sent to the motor units is

    delta_tau = -kappa * J# * grad_y phi(y),

where y is the task variable the potential is written in (image coordinates, a
Cartesian position, fingertip force magnitudes, joint angles), J = dy/dtau is the
task Jacobian and J# its (damped) pseudo-inverse. Co-articulation c_inf ◁ c_sup
projects the inferior's increment into the null space of the superior,
N = I - J_sup# J_sup, and bounds its magnitude relative to the superior's.

Everything here is plain numpy and works on float arrays and on the object
arrays of Drake's AutoDiffXd (so `Linearize` can differentiate a controller).
Symbolic Expressions are supported by the functions that need no comparisons
(`damped_pinv`, `nullspace_projector`, `controller_increment` with
`max_step=None`).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from pydrake.math import inv as _drake_inv


def _is_float(a: np.ndarray) -> bool:
    return np.asarray(a).dtype != object


def _value(x) -> float:
    """The float value of a float or AutoDiffXd scalar (for comparisons only)."""
    return float(x.value()) if hasattr(x, "value") else float(x)


def norm(v: np.ndarray):
    """Euclidean norm of a float or AutoDiffXd vector (differentiable except at 0)."""
    v = np.asarray(v)
    if _is_float(v):
        return float(np.linalg.norm(v))
    s = v.dot(v)
    return s ** 0.5 if _value(s) > 0.0 else s * 0.0


def damped_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    """Damped least-squares pseudo-inverse J# = J^T (J J^T + lambda^2 I)^-1.

    The damping keeps J# bounded near singularities (Nakamura & Hanafusa 1986;
    Wampler 1986): along a singular direction with singular value s the gain is
    s / (s^2 + lambda^2) instead of 1/s. Away from singularities (s >> lambda)
    it is the Moore-Penrose pseudo-inverse the paper names, up to a factor
    s^2 / (s^2 + lambda^2).

    Args:
        J: task Jacobian, m x n (task units per unit of tau).
        damping: lambda, in the units of J's singular values (>= 0). With 0 the
            inverse is undamped and J must have full row rank.

    Returns:
        J#, n x m.
    """
    J = np.asarray(J)
    m = J.shape[0]
    if m == 0:
        return np.zeros((J.shape[1], 0), dtype=J.dtype)
    gram = J @ J.T + (damping ** 2) * np.eye(m)
    if _is_float(J):
        return np.linalg.solve(gram, J).T
    return J.T @ _drake_inv(gram)


def nullspace_projector(J: np.ndarray, damping: float = 1e-6) -> np.ndarray:
    """N = I - J# J: maps an increment to one that leaves J's task unchanged.

    `damping` should be much smaller than the controller's own damping so that
    N is a near-exact projector (J N = lambda^2 (J J^T + lambda^2 I)^-1 J).
    """
    J = np.asarray(J)
    n = J.shape[1]
    return np.eye(n) - damped_pinv(J, damping) @ J


def saturate(delta: np.ndarray, max_step: float | None) -> np.ndarray:
    """Scales `delta` uniformly so that max |delta_i| <= max_step (direction kept)."""
    if max_step is None:
        return delta
    delta = np.asarray(delta)
    if delta.size == 0:
        return delta
    biggest = max(abs(_value(d)) for d in delta)
    if biggest <= max_step:
        return delta
    return delta * (max_step / biggest)


def saturate_each(delta: np.ndarray, max_step) -> np.ndarray:
    """Clips each entry of `delta` to [-max_step, max_step] (for decoupled joints, e.g. fingers).

    `max_step` is one bound (rad) for every entry, or one per entry (a sequence), or None."""
    if max_step is None:
        return delta
    out = np.array(delta, copy=True)
    limits = np.broadcast_to(np.asarray(max_step, dtype=float), (len(out),))
    for i, d in enumerate(out):
        if _value(d) > limits[i]:
            out[i] = d * 0.0 + limits[i]
        elif _value(d) < -limits[i]:
            out[i] = d * 0.0 - limits[i]
    return out


def controller_increment(J: np.ndarray, grad: np.ndarray, gain: float, damping: float,
                         max_step=None, per_joint: bool = False,
                         weights: np.ndarray | None = None) -> np.ndarray:
    """The controller law delta_tau = -gain * J# grad_y phi, saturated to `max_step`.

    Args:
        J: task Jacobian dy/dtau, m x n.
        grad: gradient of phi with respect to y, m.
        gain: kappa, the fraction of the Gauss-Newton step taken per control
            period (0 < kappa < 2 is stable for an exact model; see
            docs/control_basis.md).
        damping: lambda of `damped_pinv`.
        max_step: largest joint increment per control period (rad), or None;
            with `per_joint` also one bound per joint (a sequence of n).
        per_joint: clip each joint separately instead of scaling the whole
            increment (keeps decoupled fingers from slowing each other down).
        weights: w, n (> 0), or None: the weighted pseudo-inverse
            W (J W)# with W = diag(w), the increment of least |W^-1 delta|, so a
            motor variable with a small weight takes a small share of it.

    Returns:
        delta_tau, n.
    """
    if weights is None:
        delta = -gain * (damped_pinv(J, damping) @ np.asarray(grad))
    else:
        w = np.asarray(weights, dtype=float)
        delta = -gain * w * (damped_pinv(np.asarray(J) * w, damping) @ np.asarray(grad))
    return saturate_each(delta, max_step) if per_joint else saturate(delta, max_step)


@dataclasses.dataclass
class Level:
    """One controller's contribution to a prioritised composite.

    Attributes:
        delta: its own increment delta_tau over the composite's resources, n.
        jacobian: its task Jacobian over the composite's resources, m x n.
        defined: False when its sigma has no target stimulus (or it is not
            running); an undefined level neither acts nor constrains the levels
            below it.
    """

    delta: np.ndarray
    jacobian: np.ndarray
    defined: bool = True


def compose(levels: Sequence[Level], ratio: float = 1.0, nullspace_damping: float = 1e-6) -> np.ndarray:
    """Prioritised composition c_k ◁ ... ◁ c_2 ◁ c_1 (levels[0] is the most superior).

    Each defined level k > first is projected through the null space of all
    defined levels above it, N_k = I - J_aug# J_aug with J_aug the stacked
    superior Jacobians, and its magnitude is then bounded to `ratio` times the
    magnitude of the increment accumulated above it. So a superior that has
    converged (delta_sup -> 0) also quiets its inferiors, and a superior that is
    undefined ("-") leaves the inferior free, which is how SEARCHTRACK saccades
    while the tracked hue is absent (paper, Fig. 2a).

    Args:
        levels: superior first.
        ratio: bound |N delta_inf| <= ratio * |delta_sup| (>= 0).
        nullspace_damping: damping of the projector's pseudo-inverse.

    Returns:
        The composite increment, n.
    """
    if not levels:
        raise ValueError("compose needs at least one level")
    n = np.asarray(levels[0].delta).shape[0]
    dtype = object if any(not _is_float(lv.delta) or not _is_float(lv.jacobian) for lv in levels) else float
    total = np.zeros(n, dtype=dtype)
    stacked: list[np.ndarray] = []
    for lv in levels:
        if not lv.defined:
            continue
        delta = np.asarray(lv.delta)
        if not stacked:
            total = total + delta
        else:
            N = nullspace_projector(np.vstack(stacked), nullspace_damping)
            projected = N @ delta
            limit = ratio * _value(norm(total))
            size = _value(norm(projected))
            if size > limit:
                projected = projected * (limit / size) if size > 0.0 else projected * 0.0
            total = total + projected
        stacked.append(np.asarray(lv.jacobian))
    return total
