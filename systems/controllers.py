"""Controllers c(phi, sigma, tau) of the control basis as Drake systems.

A controller is a `Controller` LeafSystem around a `ControlLaw`: the law turns
its feedback signal sigma and the resource's kinematics into a potential phi,
its gradient and the task Jacobian, and the system outputs the reference
increment delta_tau = -kappa J# grad phi (see `dexter_drake.control_basis`).
A controller is named by its parts, e.g. `reach(sigma=stereo.red, tau=right_arm)`,
and that name is the system's name.

Also here: `ResourceKinematics` (frame poses and Jacobians of a resource from a
MultibodyPlant: "J comes from the plant's Jacobians"), `PrioritizedComposite`
(c_inf ◁ c_sup with any number of levels), `ReferenceIntegrator` (integrates
delta_tau into the position reference sent to the motor units) and
the analysis-only models are in `systems/analysis_models.py`.

Every system here except the saccade's target selection is templated on the
scalar type (`@TemplateSystem.define`), so closed loops built from them can be
linearised with `pydrake.systems.primitives.Linearize`.

Ports (all vectors):
    Controller inputs: `enable` (1; > 0.5 means running; unconnected: running)
        plus the law's inputs (`sigma`, poses, Jacobians).
    Controller outputs: `delta_tau` (n, rad), `phi` (1), `defined` (1: 1.0
        when sigma has a target stimulus and the controller runs, else 0.0),
        `task_jacobian` (m x n, row-major).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from dexter_drake import control_basis, perception, potentials
from dexter_drake.control_config import Gains  # noqa: F401 (the laws' gains; re-exported)

# Scalar types: double for simulation, AutoDiffXd for Linearize. Symbolic
# conversion is left out on purpose: the laws compare values (saturation,
# contact thresholds), so the polynomial analysis in dexter_drake.app.stability
# evaluates the laws on Expressions directly instead.
_SCALARS = [float, AutoDiffXd]

# Rates, offsets and the head's null-space damping are the scenario's `control:` block
# (dexter_drake.control_config); the systems here take them as arguments.


def _value(x) -> float:
    return float(x.value()) if hasattr(x, "value") else float(x)


def _finite(a) -> bool:
    a = np.asarray(a)
    if a.dtype != object:
        return bool(np.all(np.isfinite(a)))
    return all(math.isfinite(_value(x)) for x in a.ravel())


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


# ----------------------------------------------------------------------------------------------
# Control laws: the numerics of each primitive, scalar-type generic.
# ----------------------------------------------------------------------------------------------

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
                 gains: Gains = Gains(0.08, 0.03, 0.05), target_offset=(0.0, 0.0, 0.0),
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
        self.gains = gains
        self.target_offset = np.asarray(target_offset, dtype=float)

    def _target(self, sigma, state):
        if _value(sigma[perception.STEREO_FOUND]) > 0.5:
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
                 gains: Gains = Gains(0.13, 20.0, 0.1), nominal_depth: float = 1.0):
        self.name = f"track(sigma=left_image.{sigma}+right_image.{sigma}, tau={tau})"
        self.n, self.m = n, 4
        self.camera = camera
        self.inputs = {"left_sigma": perception.BLOB_SIZE, "right_sigma": perception.BLOB_SIZE,
                       "stereo_sigma": perception.STEREO_SIZE,
                       "left_camera_pose": 12, "right_camera_pose": 12,
                       "left_camera_jacobian": 6 * n, "right_camera_jacobian": 6 * n}
        self.gains = gains
        self.nominal_depth = nominal_depth

    def evaluate(self, u, state):
        sides = ("left", "right")
        found = [_value(u[f"{s}_sigma"][perception.BLOB_FOUND]) > 0.5 for s in sides]
        if not any(found):
            return False, None, None, None
        X = {s: pose_matrix(u[f"{s}_camera_pose"]) for s in sides}
        stereo = u["stereo_sigma"]
        if _value(stereo[perception.STEREO_FOUND]) > 0.5:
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
            if _value(p_C[2]) <= 0.05:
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
    """

    def __init__(self, n: int, closing_joints: Sequence[int], sigma: str = "fingertips.right",
                 tau: str = "right_hand", params: potentials.TouchParameters = potentials.TouchParameters(),
                 gains: Gains = Gains(0.08, 0.5, 0.03, per_joint=True), n_base: int = 0,
                 closed: Sequence[float] = (2.44, 2.44, 2.44), drive_base: bool = False,
                 base_weight: float = 1.0):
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
        self.params = params
        self.inputs = {"sigma": 3 * self.fingers, "position": n}
        self.inputs.update({f"tip{i + 1}_jacobian": 6 * n for i in range(self.fingers)})
        if n_base:
            self.inputs.update({f"tip{i + 1}_base_jacobian": 6 * n_base for i in range(self.fingers)})
        self.gains = gains

    @property
    def jacobian_columns(self) -> int:
        return self.n_hand + self.n_base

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
                 grid: potentials.SaccadeGrid = potentials.SaccadeGrid(),
                 gains: Gains = Gains(0.13, 1e-3, 0.15), arrive: float = 0.03, retarget: bool = True,
                 target: Sequence[float] | None = None, vergence: Sequence[int] | None = None,
                 vergence_target: Sequence[float] | float | None = None):
        from dexter_drake.resources import NEUTRAL_VERGENCE

        self.name = f"saccade(sigma=head_joints, tau={tau})"
        self.pan_tilt = list(pan_tilt)
        self.vergence = ([k for k in range(n) if k not in self.pan_tilt] if vergence is None
                         else list(vergence))
        self.n, self.m = n, 2 + len(self.vergence)
        if vergence_target is None:
            vergence_target = NEUTRAL_VERGENCE
        self.vergence_target = np.broadcast_to(np.asarray(vergence_target, dtype=float),
                                               (len(self.vergence),)).copy()
        self.grid = grid
        self.inputs = {"sigma": n}
        self.gains = gains
        self.arrive = arrive
        self.retarget = retarget
        self.target = None if target is None else np.asarray(target, dtype=float)
        if not retarget and self.target is None:
            raise ValueError("a saccade without retargeting needs a fixed target")
        # A fixed target needs no state (so the loop is one difference equation for Linearize).
        self.state_size = 2 + grid.size if retarget else 0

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
        if not _finite(target):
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
            return _value(self._enable.Eval(context)[0]) > 0.5

        def _read(self, context):
            u = {}
            for name, port in self._inputs.items():
                if not port.HasValue(context):
                    return None
                u[name] = np.asarray(port.Eval(context))
                if not _finite(u[name]):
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
                if defined and _finite(grad) and _finite(J) and _finite([phi]):
                    g = law.gains
                    delta = control_basis.controller_increment(J[:, :law.n], grad, g.gain, g.damping,
                                                               g.max_step, g.per_joint, law.increment_weights)
                    if _finite(delta):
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


# ----------------------------------------------------------------------------------------------
# Kinematics: the plant's Jacobians of a resource's frames.
# ----------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Coupling:
    """A joint that follows another: q_follower = gear * q_leader + offset (rad)."""

    follower: str
    leader: str
    gear: float
    offset: float = 0.0


@dataclasses.dataclass(frozen=True)
class FramePoint:
    """A point fixed in a plant frame, whose pose and Jacobian a resource reports.

    Attributes:
        name: output prefix, e.g. "palm" gives `palm_pose`, `palm_jacobian`.
        frame: the plant frame's name.
        model_instance: the frame's model instance name (None: unique name).
        offset: the point in that frame, m.
    """

    name: str
    frame: str
    model_instance: str | None = None
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@TemplateSystem.define("ResourceKinematics_", T_list=_SCALARS)
def ResourceKinematics_(T):

    class Impl(LeafSystem_[T]):
        """Poses and Jacobians of points on a resource, from a MultibodyPlant.

        Input `position` (the resource's joint angles, rad) and, when
        `base_joints` are given, `base_position` (the joints that carry the
        resource, e.g. the arm under a hand: they place the frames but are not
        columns of the Jacobians); outputs
        `{point}_pose` (12: p_W, R_WF row-major) and `{point}_jacobian`
        (6 x n row-major: angular rows, then translational; world frame) with
        respect to the resource's joints (couplings folded in by the chain
        rule), and with base joints `{point}_base_jacobian` (6 x n_base).
        Joints outside the resource keep their default positions.
        """

        def _construct(self, plant, joints: Sequence[str], points: Sequence[FramePoint],
                       couplings: Sequence[Coupling] = (), model_instance: str | None = None,
                       base_joints: Sequence[str] = (), base_model_instance: str | None = None,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._args = (plant, tuple(joints), tuple(points), tuple(couplings), model_instance,
                          tuple(base_joints), base_model_instance)
            self._plant = plant if T == float else plant.ToScalarType[T]()
            self._context = self._plant.CreateDefaultContext()
            instance = None if model_instance is None else self._plant.GetModelInstanceByName(model_instance)

            def joint(name):
                return (self._plant.GetJointByName(name) if instance is None
                        else self._plant.GetJointByName(name, instance))

            self._joints = [joint(j) for j in joints]
            base_instance = (None if base_model_instance is None
                             else self._plant.GetModelInstanceByName(base_model_instance))
            self._base_joints = [self._plant.GetJointByName(j) if base_instance is None
                                 else self._plant.GetJointByName(j, base_instance) for j in base_joints]
            self._couplings = [(joint(c.follower), joints.index(c.leader), c.gear, c.offset) for c in couplings]
            self._frames = []
            for pt in points:
                inst = None if pt.model_instance is None else self._plant.GetModelInstanceByName(pt.model_instance)
                frame = (self._plant.GetFrameByName(pt.frame) if inst is None
                         else self._plant.GetFrameByName(pt.frame, inst))
                self._frames.append((pt, frame))
            n = len(joints)
            self._n = n
            self._position = self.DeclareVectorInputPort("position", n)
            self._base_position = (self.DeclareVectorInputPort("base_position", len(base_joints))
                                   if base_joints else None)
            for pt, frame in self._frames:
                self.DeclareVectorOutputPort(f"{pt.name}_pose", 12,
                                             lambda c, o, f=frame, p=pt: self._calc_pose(c, o, f, p))
                self.DeclareVectorOutputPort(f"{pt.name}_jacobian", 6 * n,
                                             lambda c, o, f=frame, p=pt: self._calc_jacobian(c, o, f, p))
                if base_joints:
                    self.DeclareVectorOutputPort(
                        f"{pt.name}_base_jacobian", 6 * len(base_joints),
                        lambda c, o, f=frame, p=pt: self._calc_jacobian(c, o, f, p, base=True))

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._args, converter=converter)

        def _set(self, context):
            if self._base_position is not None and self._base_position.HasValue(context):
                for joint, value in zip(self._base_joints, np.asarray(self._base_position.Eval(context))):
                    joint.set_angle(self._context, value)
            q = np.asarray(self._position.Eval(context))
            for joint, value in zip(self._joints, q):
                joint.set_angle(self._context, value)
            for follower, leader, gear, offset in self._couplings:
                follower.set_angle(self._context, gear * q[leader] + offset)

        def _calc_pose(self, context, output, frame, pt):
            self._set(context)
            X = frame.CalcPoseInWorld(self._context)
            p = X.multiply(np.asarray(pt.offset, dtype=float))
            output.SetFromVector(np.concatenate([np.asarray(p), np.asarray(X.rotation().matrix()).ravel()]))

        def _calc_jacobian(self, context, output, frame, pt, base: bool = False):
            self._set(context)
            plant = self._plant
            world = plant.world_frame()
            Jfull = plant.CalcJacobianSpatialVelocity(self._context, JacobianWrtVariable.kV, frame,
                                                      np.asarray(pt.offset, dtype=float), world, world)
            if base:
                J = np.zeros((6, len(self._base_joints)), dtype=Jfull.dtype)
                for k, joint in enumerate(self._base_joints):
                    J[:, k] = Jfull[:, joint.velocity_start()]
                output.SetFromVector(J.ravel())
                return
            J = np.zeros((6, self._n), dtype=Jfull.dtype)
            for k, joint in enumerate(self._joints):
                J[:, k] = Jfull[:, joint.velocity_start()]
            for follower, leader, gear, offset in self._couplings:
                J[:, leader] = J[:, leader] + gear * Jfull[:, follower.velocity_start()]
            output.SetFromVector(J.ravel())

    return Impl


ResourceKinematics = ResourceKinematics_[None]


# ----------------------------------------------------------------------------------------------
# Composition, reference integration and a motor-unit model.
# ----------------------------------------------------------------------------------------------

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
                defined = _value(pdef.Eval(context)[0]) > 0.5 and _finite(d) and _finite(Jk)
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
                lo = max(self._lower[i], _value(measured[i]) - self._max_lead)
                hi = min(self._upper[i], _value(measured[i]) + self._max_lead)
                if _value(out[i]) < lo:
                    out[i] = out[i] * 0.0 + lo
                elif _value(out[i]) > hi:
                    out[i] = out[i] * 0.0 + hi
            return out

        def _initialise(self, context, discrete_state):
            measured = np.asarray(self._measured.Eval(context))
            if _finite(measured):
                discrete_state.set_value(self._q, measured)

        def _integrate(self, context, discrete_state):
            q = np.asarray(context.get_discrete_state(self._q).CopyToVector())
            delta = np.asarray(self._delta.Eval(context))
            measured = np.asarray(self._measured.Eval(context))
            if not (_finite(delta) and _finite(measured)):
                return  # hold the reference: nothing non-finite reaches the motor units
            discrete_state.set_value(self._q, self._clamp(q + delta, measured))

    return Impl


ReferenceIntegrator = ReferenceIntegrator_[None]
