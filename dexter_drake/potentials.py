"""Potentials phi of the control basis, with analytic gradients.

Each potential is written in a task variable y (image coordinates, a Cartesian
position, fingertip force magnitudes, joint angles) as a positive-definite
quadratic phi(y) = 1/2 |W (y - y_ref)|^2, so its only critical point is the
global minimum y = y_ref: it is free of local minima on its whole domain, which
is what the paper asks of phi (Sec. II-1, Fig. 1). The gradient is returned
with respect to y; a controller maps it to the motor variables with the task
Jacobian (see `dexter_drake.control_basis.controller_increment`).

All functions work on float arrays and on AutoDiffXd object arrays (and those
without comparisons on symbolic Expressions), so the controllers built on them
can be linearised by Drake.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


def _value(x) -> float:
    return float(x.value()) if hasattr(x, "value") else float(x)


def quadratic_potential(y: np.ndarray, y_ref: np.ndarray, weights: np.ndarray | None = None):
    """phi = 1/2 sum_i w_i (y_i - y_ref_i)^2 and its gradient w (y - y_ref).

    Args:
        y: task variable, m.
        y_ref: its reference, m.
        weights: optional positive weights, m (default 1).

    Returns:
        (phi, grad): a scalar and an m-vector in the units of y^2 and y.
    """
    e = np.asarray(y) - np.asarray(y_ref)
    w = np.ones(e.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    grad = w * e
    return 0.5 * e.dot(grad), grad


def track_potential(u: np.ndarray, u_ref: np.ndarray):
    """Image-space squared error (track): phi = 1/2 |u - u_ref|^2, px^2.

    Args:
        u: stacked blob centroids, e.g. [u_L, v_L, u_R, v_R] (px).
        u_ref: where they should be, usually the principal points (px).
    """
    return quadratic_potential(u, u_ref)


def reach_potential(x: np.ndarray, x_ref: np.ndarray):
    """Cartesian squared error (reach): phi = 1/2 |x - x_ref|^2, m^2.

    Args:
        x: the hand's control point, world frame (m).
        x_ref: the triangulated target, world frame (m).
    """
    return quadratic_potential(x, x_ref)


def saccade_potential(q: np.ndarray, q_target: np.ndarray):
    """Gaze squared error in joint space (search): phi = 1/2 |q - q*|^2, rad^2.

    The target q* is the least-visited gaze direction (see `SaccadeGrid`), so
    descending phi drives the gaze towards unexplored directions; phi itself
    is a quadratic with a single minimum.
    """
    return quadratic_potential(q, q_target)


def joint_limit_potential(q: np.ndarray, lower: np.ndarray, upper: np.ndarray):
    """Joint-limit avoidance: phi = 1/2 sum ((q - mid) / half_range)^2 (dimensionless).

    Minimal at the centre of every joint's range and rising to 1/2 per joint at
    a limit. Used as the most inferior objective of a composite, so it only
    acts in the null space of the task.

    Returns:
        (phi, grad) with grad in 1/rad.
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    mid = 0.5 * (lower + upper)
    half = 0.5 * (upper - lower)
    if np.any(half <= 0.0):
        raise ValueError("joint_limit_potential needs upper > lower for every joint")
    return quadratic_potential(q, mid, 1.0 / half ** 2)


@dataclasses.dataclass(frozen=True)
class TouchParameters:
    """The contact potential's parameters.

    Attributes:
        reference_force: the force each fingertip should press with, N.
        contact_threshold: |f| above which a fingertip counts as in contact, N.
        stiffness: estimated contact stiffness k_c, N/m.
        servo_stiffness: stiffness of the finger's position servo, N m/rad
            (the PD gain kp), or None for an ideal servo. A fingertip pressed
            along -n through its flexion joint j feels the contact and the
            servo in series, k = 1 / (1 / k_c + (n^T J_j)^2 / kp), and that k
            is used in the task Jacobian d|f_i|/dq = -k n_i^T J_i. A wrong
            estimate only rescales the loop gain.
        closing_lever: for a fingertip not yet in contact, the assumed
            sensitivity of its force to its own flexion joint, m (force grows
            as k * lever per rad of closing), so the finger closes until it
            meets the surface: a guarded move. The closing step per control
            period is gain * (gap + reference_force / (k * lever)) rad, bounded by
            the touch law's step for a free finger (`TouchLaw.closing_max_step`):
            a small lever keeps it large up to the closed position.
        base_servo_stiffness: the servo stiffness (kp, N m/rad) of each joint
            carrying the hand (the arm), for Jacobians with base columns after
            the hand's: a fingertip pinned against something fixed is then
            held by the arm's servos in series too, k = 1 / (1 / k_c +
            (n^T J_j)^2 / kp + sum_b (n^T J_b)^2 / kp_b), which is what a
            touch that also moves the arm needs (docs/schemas.md). None: the
            arm is taken as rigid.
    """

    reference_force: float = 2.0
    contact_threshold: float = 0.3
    stiffness: float = 2000.0
    closing_lever: float = 0.01
    servo_stiffness: float | None = None
    base_servo_stiffness: tuple[float, ...] | None = None


def touch_task(forces: np.ndarray, tip_jacobians: np.ndarray, closing_joints: list[int],
               params: TouchParameters, q=None, closed=None):
    """The contact potential (touch) and its task Jacobian.

    The task variable is one number per fingertip, y_i, and
    phi = 1/2 sum_i (y_i - f_ref)^2 (N^2), minimal when every fingertip presses
    with the reference force. For a fingertip in contact, y_i = |f_i| and the
    contact normal is sensed as n_i = f_i / |f_i| (f_i is the force on the
    fingertip, pointing out of the surface): pushing the tip against the
    surface raises the force, d y_i / dq = -k n_i^T J_i (k: the contact in
    series with the finger's servo, see TouchParameters). A fingertip not yet in
    contact makes a guarded move along its own flexion joint: y_i =
    -k lever (closed_i - q_i) <= 0, the force it would have if the surface were
    at the fully closed position. y_i rises as the finger closes (so phi
    falls, and the predicate sees a transient, not quiescence), d y_i / d q_i =
    k lever, and a finger that closes fully without meeting anything comes to
    rest with y_i = 0: touch then quiesces short of its reference, as the
    paper's REACHTOUCH does when nothing is in reach.

    Args:
        forces: fingertip forces, 3 per fingertip, stacked (N, world frame).
        tip_jacobians: translational Jacobians of the fingertips, stacked,
            (3 * fingers) x n (m/rad); extra columns after the hand's own (e.g.
            the arm's) are allowed and reported in J.
        closing_joints: for each fingertip, the column of its flexion joint.
        params: reference force, threshold, stiffness, lever.
        q: the hand's joint positions (for the guarded move); None gives y_i = 0.
        closed: the flexion joints' fully closed positions (rad), one per fingertip.

    Returns:
        (defined, phi, grad, J): defined is False when no fingertip is in
        contact ("-": no target stimulus); phi in N^2; grad in N; J in N/rad.
    """
    f = np.asarray(forces).reshape(-1, 3)
    Jt = np.asarray(tip_jacobians)
    fingers = f.shape[0]
    n = Jt.shape[1]
    dtype = object if (f.dtype == object or Jt.dtype == object or (q is not None and np.asarray(q).dtype == object)) \
        else float
    y = np.zeros(fingers, dtype=dtype)
    J = np.zeros((fingers, n), dtype=dtype)
    contact = False
    for i in range(fingers):
        fi = f[i]
        magnitude_sq = fi.dot(fi)
        magnitude = magnitude_sq ** 0.5 if _value(magnitude_sq) > 0.0 else magnitude_sq * 0.0
        if _value(magnitude) > params.contact_threshold:
            contact = True
            normal = fi / magnitude
            y[i] = magnitude
            row = normal @ Jt[3 * i:3 * i + 3, :]
            k = params.stiffness
            if params.servo_stiffness or params.base_servo_stiffness:
                compliance = 1.0 / params.stiffness
                if params.servo_stiffness:
                    lever = row[closing_joints[i]]
                    compliance = compliance + lever * lever / params.servo_stiffness
                if params.base_servo_stiffness:
                    base = row[n - len(params.base_servo_stiffness):]
                    compliance = compliance + sum(b * b / kb for b, kb in zip(base, params.base_servo_stiffness))
                k = 1.0 / compliance
            J[i, :] = -k * row
        else:
            slope = params.stiffness * params.closing_lever
            if q is not None and closed is not None:
                gap = closed[i] - q[closing_joints[i]]
                y[i] = -slope * gap if _value(gap) > 0.0 else gap * 0.0
            J[i, closing_joints[i]] = slope
    phi, grad = quadratic_potential(y, np.full(fingers, params.reference_force))
    return contact, phi, grad, J


@dataclasses.dataclass(frozen=True)
class SaccadeGrid:
    """The gaze directions the search potential chooses from.

    Pan and tilt ranges are split into a grid of cells; the saccade target is
    the centre of the least-visited cell (ties: the one nearest the current
    gaze, then the lowest index), so the gaze is driven towards unexplored
    directions and covers the grid before it repeats.

    Attributes:
        pan_range: [lo, hi] rad.
        tilt_range: [lo, hi] rad.
        cells: (pan cells, tilt cells).
    """

    pan_range: tuple[float, float] = (-0.9, 0.9)
    tilt_range: tuple[float, float] = (-0.6, 0.1)
    cells: tuple[int, int] = (5, 3)

    @property
    def size(self) -> int:
        return self.cells[0] * self.cells[1]

    def centre(self, index: int) -> np.ndarray:
        """(pan, tilt) of cell `index` (row-major over tilt, then pan), rad."""
        i, j = index % self.cells[0], index // self.cells[0]
        pan = self.pan_range[0] + (i + 0.5) * (self.pan_range[1] - self.pan_range[0]) / self.cells[0]
        tilt = self.tilt_range[0] + (j + 0.5) * (self.tilt_range[1] - self.tilt_range[0]) / self.cells[1]
        return np.array([pan, tilt])

    def cell_of(self, pan_tilt: np.ndarray) -> int:
        """Index of the cell containing (pan, tilt), clamped to the grid."""
        fp = (float(pan_tilt[0]) - self.pan_range[0]) / (self.pan_range[1] - self.pan_range[0])
        ft = (float(pan_tilt[1]) - self.tilt_range[0]) / (self.tilt_range[1] - self.tilt_range[0])
        i = min(max(int(math.floor(fp * self.cells[0])), 0), self.cells[0] - 1)
        j = min(max(int(math.floor(ft * self.cells[1])), 0), self.cells[1] - 1)
        return j * self.cells[0] + i

    def next_target(self, visits: np.ndarray, pan_tilt: np.ndarray) -> int:
        """The least-visited cell, ties broken by distance to the gaze, then index."""
        visits = np.asarray(visits, dtype=float)
        here = np.asarray(pan_tilt, dtype=float)
        best = None
        for k in range(self.size):
            key = (visits[k], float(np.linalg.norm(self.centre(k) - here)), k)
            if best is None or key < best:
                best = key
        return best[2]
