"""The control laws: what each primitive c(phi, sigma, tau) computes, as plain numerics.

A `ControlLaw` turns its feedback signal sigma (and the resource's kinematics)
into a potential phi, its gradient and the task Jacobian; `Controller`
(systems/controllers.py) wraps one in a Drake system and applies the control
basis's increment delta_tau = -kappa J# grad phi (`control_basis`). A law is
named by its parts, e.g. `reach(sigma=stereo.red, tau=right_arm)`.

Every law works on float arrays and on the object arrays of Drake's
AutoDiffXd, so the closed loops built from them can be linearised; the laws
compare values (saturation, contact thresholds), so symbolic Expressions are
evaluated on the laws directly where needed (the saccade's SOS proof).
Gains: `control_config.Gains` (the scenario's `control:` block); a law built
without them takes the block's defaults, so no number is written twice.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from dexter_drake import perception, potentials
from dexter_drake.control_config import ArmControl, Gains, HeadControl, saccade_grid, touch_parameters
from dexter_drake.resources import NEUTRAL_VERGENCE

#: The control block's defaults: a law built without gains gets the layer's (one place each).
_HEAD, _ARM = HeadControl(), ArmControl()


def scalar_value(x) -> float:
    """The float value of a float or AutoDiffXd scalar (for comparisons only)."""
    return float(x.value()) if hasattr(x, "value") else float(x)


def all_finite(a) -> bool:
    """True when every entry of a float or AutoDiffXd array is finite."""
    a = np.asarray(a)
    if a.dtype != object:
        return bool(np.all(np.isfinite(a)))
    return all(math.isfinite(scalar_value(x)) for x in a.ravel())


def pose_vector(X) -> np.ndarray:
    """A pose as the 12-vector used on pose ports: [p (3), R row-major (9)]."""
    return np.concatenate([np.asarray(X.translation()), np.asarray(X.rotation().matrix()).ravel()])


def pose_matrix(v: np.ndarray) -> np.ndarray:
    """A 12-vector pose back to a 4x4 homogeneous matrix (float or object)."""
    v = np.asarray(v)
    X = np.zeros((4, 4), dtype=v.dtype)
    X[:3, :3] = v[3:12].reshape(3, 3)
    X[:3, 3] = v[:3]
    X[3, 3] = 1.0
    return X


class ControlLaw:
    """What a primitive controller computes; subclasses define `evaluate`.

    Attributes:
        name: the controller's name, e.g. "reach(sigma=stereo.red, tau=right_arm)".
        n: number of motor variables tau.
        m: task dimension.
        inputs: input port name -> size (besides `enable`).
        gains: see `Gains`.
        state_size: size of the law's discrete state (0: stateless).
        jacobian_columns: columns of the task Jacobian it reports: its own n
            motor variables first, then any joints that carry the resource
            (e.g. touch reports d|f|/dq for the arm too, so that a composite
            can keep an inferior reach out of the fingertip forces).
        increment_weights: per motor variable, how much it takes part in the
            increment (see control_basis.controller_increment); None: all equally.
    """

    name: str = "controller"
    n: int = 0
    m: int = 0
    inputs: dict[str, int] = {}
    gains: Gains = Gains(0.3, 0.01, None)
    state_size: int = 0
    increment_weights: np.ndarray | None = None

    @property
    def jacobian_columns(self) -> int:
        return self.n

    def evaluate(self, u: dict[str, np.ndarray], state: np.ndarray):
        """Returns (defined, phi, grad (m), J (m x jacobian_columns)) for inputs `u`."""
        raise NotImplementedError

    def step_limit(self, u: dict[str, np.ndarray]):
        """The largest joint increment per control period for inputs `u`, rad: the
        gains' `max_step` (one bound; a law may give one per motor variable)."""
        return self.gains.max_step

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.state_size)

    def update_state(self, u: dict[str, np.ndarray], state: np.ndarray, running: bool) -> np.ndarray:
        return state


class ReachLaw(ControlLaw):
    """reach: Cartesian squared error between the hand's control point and a 3-D target.

    Inputs: `sigma` (stereo features, see `dexter_drake.perception` STEREO_*),
    `hand_pose` (12), `hand_jacobian` (6 x n: angular rows, then translational).

    With `approach` (a unit vector, world frame) the task also aligns the hand
    frame's z axis (the BarrettHand's approach direction, out of the palm) with
    it: y = [p; w z_F], phi = 1/2 |p - x*|^2 + 1/2 w^2 |z_F - a|^2, and
    d z_F / dq = -[z_F]x J_w. The orientation term's only minimum is z_F = a
    (its other critical point, z_F = -a, is a maximum). `approach_weight` w
    (m) trades a radian of misalignment against metres of position error.

    With `hold_time` > 0 the last triangulated target is remembered (discrete
    state [held, x, y, z, time since last seen]) and used for up to
    `hold_time` seconds after the stimulus disappears while the reach runs, so
    a hand that hides the object from the cameras on its final approach still
    arrives; after that, or when the reach stops, sigma is "-" again.
    """

    def __init__(self, n: int, sigma: str = "stereo.red", tau: str = "right_arm",
                 gains: Gains | None = None, target_offset=(0.0, 0.0, 0.0),
                 approach=None, approach_weight: float = 0.1, hold_time: float = 0.0,
                 period: float | None = None):
        if hold_time > 0 and not period:
            raise ValueError("ReachLaw: a hold_time needs the control period")
        self.name = f"reach(sigma={sigma}, tau={tau})"
        self.hold_time, self.period = hold_time, period
        self.state_size = 5 if hold_time > 0 else 0
        self.approach = None if approach is None else np.asarray(approach, dtype=float) / np.linalg.norm(approach)
        self.approach_weight = approach_weight
        self.n, self.m = n, 3 if self.approach is None else 6
        self.inputs = {"sigma": perception.STEREO_SIZE, "hand_pose": 12, "hand_jacobian": 6 * n}
        self.gains = gains if gains is not None else _ARM.reach
        self.target_offset = np.asarray(target_offset, dtype=float)

    def _target(self, sigma, state):
        if scalar_value(sigma[perception.STEREO_FOUND]) > 0.5:
            return sigma[perception.STEREO_X]
        if self.state_size and state[0] > 0.5 and state[4] < self.hold_time:
            return state[1:4]
        return None

    def evaluate(self, u, state):
        target = self._target(u["sigma"], state)
        if target is None:
            return False, None, None, None
        pose = u["hand_pose"]
        x = pose[:3]
        Jall = u["hand_jacobian"].reshape(6, self.n)
        J = Jall[3:6, :]
        phi, grad = potentials.reach_potential(x, target + self.target_offset)
        if self.approach is None:
            return True, phi, grad, J
        w = self.approach_weight
        z = pose[3:12].reshape(3, 3)[:, 2]
        skew = np.array([[0.0 * z[0], -z[2], z[1]], [z[2], 0.0 * z[0], -z[0]], [-z[1], z[0], 0.0 * z[0]]])
        phi_o, grad_o = potentials.quadratic_potential(w * z, w * self.approach)
        J_o = -w * (skew @ Jall[0:3, :])
        return True, phi + phi_o, np.concatenate([grad, grad_o]), np.vstack([J, J_o])

    def update_state(self, u, state, running):
        new = np.zeros(self.state_size)
        if not running:
            return new  # forget the target when the reach stops
        sigma = np.asarray(u["sigma"], dtype=float)
        if sigma[perception.STEREO_FOUND] > 0.5:
            new[0], new[1:4], new[4] = 1.0, sigma[perception.STEREO_X], 0.0
        elif state[0] > 0.5:
            new[:] = state
            new[4] = state[4] + self.period
        return new


class TrackLaw(ControlLaw):
    """track: image-space squared error of the target's blob centroid in BOTH images.

    The task variable is y = [u_L, v_L, u_R, v_R] (px), driven to the principal
    points: phi = 1/2 (|u_L - c|^2 + |u_R - c|^2) (px^2). On the BiSight head
    (pan, tilt, left and right vergence) the pair can fixate the target: tilt
    centres both images vertically, pan and the vergences centre them
    horizontally, so the disparity is nulled. J (4 x n) is the camera model's
    interaction matrix times each camera frame's plant Jacobian; a vergence
    joint moves only its own camera, so its column is zero in the other
    camera's rows (that comes from the kinematics).

    A camera that does not see the target contributes the predicted pixel of
    the target estimate instead (its projection, possibly outside the image),
    so its vergence still turns towards the target until it appears; a camera
    the estimate is behind contributes zero rows.

    Inputs: `left_sigma`, `right_sigma` (blob features), `stereo_sigma` (for
    the target's depth), `left_camera_pose`, `right_camera_pose` (12),
    `left_camera_jacobian`, `right_camera_jacobian` (6 x n). Without a
    triangulation the target is placed at `nominal_depth` along the ray of the
    camera that sees it.
    """

    def __init__(self, n: int, camera: perception.CameraModel, sigma: str = "red", tau: str = "head",
                 gains: Gains | None = None, nominal_depth: float | None = None):
        self.name = f"track(sigma=left_image.{sigma}+right_image.{sigma}, tau={tau})"
        self.n, self.m = n, 4
        self.camera = camera
        self.inputs = {"left_sigma": perception.BLOB_SIZE, "right_sigma": perception.BLOB_SIZE,
                       "stereo_sigma": perception.STEREO_SIZE,
                       "left_camera_pose": 12, "right_camera_pose": 12,
                       "left_camera_jacobian": 6 * n, "right_camera_jacobian": 6 * n}
        self.gains = gains if gains is not None else _HEAD.track
        self.nominal_depth = nominal_depth if nominal_depth is not None else _HEAD.track_nominal_depth

    def evaluate(self, u, state):
        sides = ("left", "right")
        found = [scalar_value(u[f"{s}_sigma"][perception.BLOB_FOUND]) > 0.5 for s in sides]
        if not any(found):
            return False, None, None, None
        X = {s: pose_matrix(u[f"{s}_camera_pose"]) for s in sides}
        stereo = u["stereo_sigma"]
        if scalar_value(stereo[perception.STEREO_FOUND]) > 0.5:
            p_W = stereo[perception.STEREO_X]
        else:
            s = sides[found.index(True)]
            sig = u[f"{s}_sigma"]
            ray = self.camera.ray(sig[perception.BLOB_U:perception.BLOB_V + 1]) * self.nominal_depth
            p_W = X[s][:3, :3] @ ray + X[s][:3, 3]
        centre = self.camera.principal_point
        ys, Js, used = [], [], False
        for k, s in enumerate(sides):
            R, p = X[s][:3, :3], X[s][:3, 3]
            p_C = R.T @ (p_W - p)
            if scalar_value(p_C[2]) <= 0.05:
                # The target estimate is behind this camera: no residual from it.
                ys.append(centre + 0.0 * p_W[:2])
                Js.append(np.zeros((2, self.n), dtype=p_W.dtype))
                continue
            Jc = u[f"{s}_camera_jacobian"].reshape(6, self.n)
            dpC = perception.point_in_camera_jacobian(R, p, p_W, Jc[0:3, :], Jc[3:6, :])
            if found[k]:
                ys.append(u[f"{s}_sigma"][perception.BLOB_U:perception.BLOB_V + 1])
                used = True
            else:
                ys.append(self.camera.project(p_C))
            Js.append(self.camera.image_jacobian(p_C) @ dpC)
        if not used:
            return False, None, None, None
        y = np.concatenate(ys)
        J = np.vstack(Js)
        phi, grad = potentials.track_potential(y, np.concatenate([centre, centre]))
        return True, phi, grad, J


class TouchLaw(ControlLaw):
    """touch: the contact potential on the fingertip force magnitudes.

    Inputs: `sigma` (fingertip forces, 3 per fingertip, N, world frame),
    `position` (the hand's joints, for the guarded move of fingers not yet in
    contact; `closed` are their fully closed positions) and
    `tip{i}_jacobian` (6 x n) for each fingertip i = 1..fingers; with
    `n_base` > 0 also `tip{i}_base_jacobian` (6 x n_base: the fingertips'
    Jacobians with respect to the arm carrying the hand). The reported task
    Jacobian covers hand and arm, so reach ◁ touch projects the reach out of
    the fingertip forces. The increment acts on the hand only, or with
    `drive_base` on hand and arm (tau = [hand, arm]): a fingertip pinned by
    the arm against something fixed is then relieved by moving the arm back,
    not only by bending the finger. `base_weight` (< 1) makes the arm take a
    smaller share of each increment than the fingers (a weighted
    pseudo-inverse), so the fingers regulate quickly and the arm relieves
    only what they cannot.

    `closing_max_step` (rad per control period) bounds the guarded move of a
    finger not in contact instead of the gains' `max_step`: a finger closing
    on nothing is a position move in free space, not a force regulation, so
    it may run at the hand's joint speed while fingers in contact (and the
    arm) keep the smaller step that regulates their force.
    """

    def __init__(self, n: int, closing_joints: Sequence[int], sigma: str = "fingertips.right",
                 tau: str = "right_hand", params: potentials.TouchParameters | None = None,
                 gains: Gains | None = None, n_base: int = 0,
                 closed: Sequence[float] = (2.44, 2.44, 2.44), drive_base: bool = False,
                 base_weight: float = 1.0, closing_max_step: float | None = None):
        if drive_base and not n_base:
            raise ValueError("TouchLaw: drive_base needs the base's joints (n_base > 0)")
        self.name = f"touch(sigma={sigma}, tau={tau})"
        self.closed = np.asarray(closed, dtype=float)
        self.fingers = len(closing_joints)
        self.n_hand, self.m = n, self.fingers
        self.n = n + n_base if drive_base else n
        self.n_base = n_base
        if drive_base:
            self.increment_weights = np.concatenate([np.ones(n), np.full(n_base, base_weight)])
        self.closing_joints = list(closing_joints)
        self.params = params if params is not None else touch_parameters(_ARM, None)
        self.inputs = {"sigma": 3 * self.fingers, "position": n}
        self.inputs.update({f"tip{i + 1}_jacobian": 6 * n for i in range(self.fingers)})
        if n_base:
            self.inputs.update({f"tip{i + 1}_base_jacobian": 6 * n_base for i in range(self.fingers)})
        self.gains = gains if gains is not None else _ARM.touch
        self.closing_max_step = _ARM.closing_max_step if closing_max_step is None else closing_max_step

    @property
    def jacobian_columns(self) -> int:
        return self.n_hand + self.n_base

    def step_limit(self, u):
        """Per motor variable: `closing_max_step` on the flexion joint of each finger
        not in contact (|f_i| <= the contact threshold), the gains' `max_step` elsewhere."""
        g = self.gains.max_step
        if g is None or not self.gains.per_joint or self.closing_max_step == g:
            return g
        limits = np.full(self.n, float(g))
        f = u["sigma"]
        for i, joint in enumerate(self.closing_joints):
            fi = f[3 * i:3 * i + 3]
            if sum(scalar_value(x) ** 2 for x in fi) <= self.params.contact_threshold ** 2:
                limits[joint] = self.closing_max_step
        return limits

    def evaluate(self, u, state):
        rows = []
        for i in range(self.fingers):
            J_hand = u[f"tip{i + 1}_jacobian"].reshape(6, self.n_hand)[3:6, :]
            if self.n_base:
                J_hand = np.hstack([J_hand, u[f"tip{i + 1}_base_jacobian"].reshape(6, self.n_base)[3:6, :]])
            rows.append(J_hand)
        defined, phi, grad, J = potentials.touch_task(u["sigma"], np.vstack(rows), self.closing_joints,
                                                      self.params, u["position"], self.closed)
        if not defined:
            return False, None, None, None
        return True, phi, grad, J


class SaccadeLaw(ControlLaw):
    """saccade (search): drives pan/tilt towards the least-visited gaze direction.

    Input: `sigma` (the head's joint positions, proprioceptive). State:
    [target pan, target tilt, visits per grid cell]. When the gaze arrives
    within `arrive` rad of its target, the target cell is counted as visited
    and the next least-visited cell becomes the target. With `retarget=False`
    the target stays fixed (for stability analysis).

    On a head with vergence joints (columns `vergence`, default: every column
    after pan and tilt) the saccade also holds them at a neutral, converged
    value (`vergence_target`, default resources.NEUTRAL_VERGENCE): the task
    is y = [pan, tilt, vergence...] with J = the matching rows of I, so the
    pan/tilt rows have zero vergence columns and each vergence row only its
    own joint; phi = 1/2 |y - y*|^2 (rad^2).
    """

    def __init__(self, n: int, pan_tilt: tuple[int, int] = (0, 1), tau: str = "head",
                 grid: potentials.SaccadeGrid | None = None,
                 gains: Gains | None = None, arrive: float | None = None, retarget: bool = True,
                 target: Sequence[float] | None = None, vergence: Sequence[int] | None = None,
                 vergence_target: Sequence[float] | float | None = None):
        self.name = f"saccade(sigma=head_joints, tau={tau})"
        self.pan_tilt = list(pan_tilt)
        self.vergence = ([k for k in range(n) if k not in self.pan_tilt] if vergence is None
                         else list(vergence))
        self.n, self.m = n, 2 + len(self.vergence)
        if vergence_target is None:
            vergence_target = NEUTRAL_VERGENCE
        self.vergence_target = np.broadcast_to(np.asarray(vergence_target, dtype=float),
                                               (len(self.vergence),)).copy()
        self.grid = grid if grid is not None else saccade_grid(_HEAD.saccade_grid)
        self.inputs = {"sigma": n}
        self.gains = gains if gains is not None else _HEAD.saccade
        self.arrive = arrive if arrive is not None else _HEAD.saccade_arrive
        self.retarget = retarget
        self.target = None if target is None else np.asarray(target, dtype=float)
        if not retarget and self.target is None:
            raise ValueError("a saccade without retargeting needs a fixed target")
        # A fixed target needs no state (so the loop is one difference equation for Linearize).
        self.state_size = 2 + self.grid.size if retarget else 0

    def initial_state(self):
        state = np.zeros(self.state_size)
        if self.retarget:
            # The first update chooses the target from the gaze (NaN: none yet), unless given.
            state[:2] = self.target if self.target is not None else np.nan
        return state

    def _target(self, state):
        return state[:2] if self.retarget else self.target

    def evaluate(self, u, state):
        target = self._target(state)
        if not all_finite(target):
            return False, None, None, None
        columns = self.pan_tilt + self.vergence
        q = u["sigma"][columns]
        J = np.zeros((self.m, self.n))
        for row, column in enumerate(columns):
            J[row, column] = 1.0
        phi, grad = potentials.saccade_potential(q, np.concatenate([target, self.vergence_target]))
        return True, phi, grad, J

    def update_state(self, u, state, running):
        if not self.retarget or not running:
            return state
        new = np.array(state, dtype=float)
        q = np.asarray(u["sigma"], dtype=float)[self.pan_tilt]
        visits = new[2:]
        if not np.all(np.isfinite(new[:2])):
            visits[self.grid.cell_of(q)] += 1.0  # where the gaze starts counts as seen
            new[:2] = self.grid.centre(self.grid.next_target(visits, q))
        elif np.linalg.norm(q - new[:2]) < self.arrive:
            visits[self.grid.cell_of(new[:2])] += 1.0
            new[:2] = self.grid.centre(self.grid.next_target(visits, q))
        return new


class JointLimitLaw(ControlLaw):
    """Joint-limit avoidance, an inferior objective: J = I on the resource.

    Input: `sigma` (the resource's joint positions).
    """

    def __init__(self, lower: Sequence[float], upper: Sequence[float], tau: str = "right_arm",
                 gains: Gains = Gains(0.05, 1e-3, 0.02)):
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.name = f"joint_limits(sigma={tau}_joints, tau={tau})"
        self.n = self.m = len(self.lower)
        self.inputs = {"sigma": self.n}
        self.gains = gains

    def evaluate(self, u, state):
        phi, grad = potentials.joint_limit_potential(u["sigma"], self.lower, self.upper)
        return True, phi, grad, np.eye(self.n)
