"""Dexter's named resources: the motor resources the control basis composes.

The control basis (Hart 2009, Sec. II) builds controllers c(phi, sigma, tau)
from potentials, feedback signals sigma and *motor resources* tau. Dexter's
motor resources are its left and right arms, left and right hands, and its
BiSight head (pan, tilt and one vergence joint per camera). This module names
them once, so that controllers, the station's ports and the tests agree on
which joints a resource owns, where its positions and velocities sit in the
plant's state, what its limits are, and how a named frame on it (palm,
fingertips, camera) moves with its joints (Jacobians).

Static facts (joint names, frame names, home posture) are plain data; the
`Resource` records are read from a finalised MultibodyPlant by `make_resources`,
so the limits they report are the plant's own.

Units: rad, rad/s, N m, m.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Iterable, Sequence

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - typing only
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.framework import Context

RESOURCE_NAMES: tuple[str, ...] = ("left_arm", "right_arm", "left_hand", "right_hand", "head")
ARMS: tuple[str, ...] = ("left_arm", "right_arm")
HANDS: tuple[str, ...] = ("left_hand", "right_hand")
SIDES: tuple[str, ...] = ("left", "right")

ARM_JOINTS: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 8))
# The BarrettHand's four motors: one spread motor (fingers 1 and 2, opposite
# senses) and one per finger driving the inner joint; the distal joints and
# finger 2's spread follow through coupler constraints (HAND_COUPLERS).
HAND_JOINTS: tuple[str, ...] = ("f1_spread", "f1_inner", "f2_inner", "f3_inner")
# The BiSight head: pan, tilt, then each camera's vergence (positive turns that
# camera inwards, bisight_head.sdf).
HEAD_JOINTS: tuple[str, ...] = ("pan", "tilt", "left_vergence", "right_vergence")

# (follower, leader, gear_ratio, offset): q_follower = ratio * q_leader + offset.
# dexter_parameters.md: q_distal ~ q_inner / 3 (the 45 deg fixed offset is the
# distal link's built-in bend in bh8.sdf, so the joint offset here is 0).
HAND_COUPLERS: tuple[tuple[str, str, float, float], ...] = (
    ("f2_spread", "f1_spread", 1.0, 0.0),
    ("f1_distal", "f1_inner", 1.0 / 3.0, 0.0),
    ("f2_distal", "f2_inner", 1.0 / 3.0, 0.0),
    ("f3_distal", "f3_inner", 1.0 / 3.0, 0.0),
)

FINGERTIP_BODIES: tuple[str, ...] = ("finger1_tip", "finger2_tip", "finger3_tip")

# The shoulder point (J1/J2 axes intersection) above the WAM's base mounting
# face, m (WAM manual; also in wam7.sdf as the `dh_base` frame).
WAM_SHOULDER_ABOVE_BASE = 0.346

# Home posture (rad): palms 0.2-0.3 m above the table, beside the balls'
# region so they do not hide it from the cameras; palms facing down; the head
# looking down at the table. Found with Drake's InverseKinematics
# (docs/robot_model.md records the targets) for the default layout.
HOME: dict[str, tuple[float, ...]] = {
    "left_arm": (-0.179, 0.670, 0.363, 2.134, -1.395, -0.905, 0.0),
    "right_arm": (0.181, 0.667, -0.370, 2.147, -1.793, 0.893, 0.0),
    "left_hand": (0.0, 0.6, 0.6, 0.6),
    "right_hand": (0.0, 0.6, 0.6, 0.6),
    "head": (0.0, -0.75, 0.1096, 0.1096),
}

# The head's neutral vergence: both cameras turned inwards by atan(b / 2 / d)
# so that their optical axes meet NEUTRAL_FIXATION_DISTANCE ahead of the
# baseline (default baseline b = 0.22 m): what the saccade holds while it
# searches, and the home posture's vergence.
NEUTRAL_FIXATION_DISTANCE = 1.0  # m
NEUTRAL_VERGENCE = 0.1096  # rad = atan(0.11 / 1.0)


def head_posture(q: Sequence[float]) -> np.ndarray:
    """A full head command from (pan, tilt) or (pan, tilt, left_vergence, right_vergence), rad.

    A 2-vector gets the neutral vergence, so callers that think of the head
    as a pan/tilt unit (start poses, examples) keep working.
    """
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape == (2,):
        return np.concatenate([q, [NEUTRAL_VERGENCE, NEUTRAL_VERGENCE]])
    return q


def full_posture(resource: str, q: Sequence[float]) -> np.ndarray:
    """`q` as a resource's full command (the head accepts a pan/tilt 2-vector, see head_posture)."""
    return head_posture(q) if resource == "head" else np.asarray(q, dtype=float)

# Which model instance owns each resource's frames, by frame name.
# Each entry: frame name -> (resource whose model instance holds it, frame name in the SDF).
_ARM_FRAMES = {
    "flange": ("{side}_arm", "flange"),
    "palm": ("{side}_hand", "palm_face"),
    "finger1_tip": ("{side}_hand", "finger1_tip"),
    "finger2_tip": ("{side}_hand", "finger2_tip"),
    "finger3_tip": ("{side}_hand", "finger3_tip"),
}
_HEAD_FRAMES = {"left_camera": ("head", "left_camera"), "right_camera": ("head", "right_camera")}


def resource_joint_names(resource: str) -> tuple[str, ...]:
    """The actuated joints of a resource, in command order."""
    if resource in ARMS:
        return ARM_JOINTS
    if resource in HANDS:
        return HAND_JOINTS
    if resource == "head":
        return HEAD_JOINTS
    raise KeyError(f"unknown resource {resource!r}; known: {', '.join(RESOURCE_NAMES)}")


def resource_frames(resource: str) -> dict[str, tuple[str, str]]:
    """Named frames of a resource: name -> (model instance name, frame name)."""
    if resource in ARMS or resource in HANDS:
        side = resource.split("_")[0]
        return {k: (m.format(side=side), f) for k, (m, f) in _ARM_FRAMES.items()}
    if resource == "head":
        return dict(_HEAD_FRAMES)
    raise KeyError(f"unknown resource {resource!r}; known: {', '.join(RESOURCE_NAMES)}")


@dataclasses.dataclass(frozen=True)
class Resource:
    """A motor resource of Dexter, as the plant sees it.

    Attributes:
        name: "left_arm", "right_arm", "left_hand", "right_hand" or "head".
        model_instance: the plant's ModelInstanceIndex (one per resource).
        joint_names: actuated joints, in command order.
        position_indices: where the joints' positions sit in the plant's q.
        velocity_indices: where their velocities sit in the plant's v.
        actuator_indices: where their actuators sit in the plant's u.
        state_indices: where [q; v] of the joints sit in the plant's state x.
        position_lower, position_upper: joint limits, rad.
        velocity_limit: |qdot| limits, rad/s.
        effort_limit: actuator effort limits, N m.
        home: the home posture, rad.
        frames: named frames: name -> (model instance name, frame name).
        coupled: (follower velocity index in v, leader column, gear ratio) for
            each joint that follows one of this resource's joints through a
            coupler constraint (the hands' distal joints and finger 2 spread).
    """

    name: str
    model_instance: object
    joint_names: tuple[str, ...]
    position_indices: np.ndarray
    velocity_indices: np.ndarray
    actuator_indices: np.ndarray
    state_indices: np.ndarray
    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity_limit: np.ndarray
    effort_limit: np.ndarray
    home: np.ndarray
    frames: dict[str, tuple[str, str]]
    coupled: tuple[tuple[int, int, float], ...] = ()

    @property
    def size(self) -> int:
        """Number of actuated joints (the length of this resource's command)."""
        return len(self.joint_names)

    def clip(self, q: Sequence[float]) -> np.ndarray:
        """Clips joint positions to the limits, rad."""
        return np.clip(np.asarray(q, dtype=float), self.position_lower, self.position_upper)


def make_resources(plant: "MultibodyPlant") -> dict[str, Resource]:
    """Reads Dexter's resources from a finalised plant that holds Dexter.

    Args:
        plant: a finalised MultibodyPlant with model instances named after
            RESOURCE_NAMES (as built by `dexter_drake.dexter_model.add_dexter`).

    Returns:
        {resource name: Resource}, in RESOURCE_NAMES order.
    """
    nq = plant.num_positions()
    out: dict[str, Resource] = {}
    for name in RESOURCE_NAMES:
        instance = plant.GetModelInstanceByName(name)
        joints = [plant.GetJointByName(j, instance) for j in resource_joint_names(name)]
        actuators = {plant.get_joint_actuator(i).joint().index(): plant.get_joint_actuator(i)
                     for i in plant.GetJointActuatorIndices(instance)}
        qi = np.array([j.position_start() for j in joints], dtype=int)
        vi = np.array([j.velocity_start() for j in joints], dtype=int)
        coupled = tuple(
            (plant.GetJointByName(follower, instance).velocity_start(),
             resource_joint_names(name).index(leader), ratio)
            for follower, leader, ratio, _ in (HAND_COUPLERS if name in HANDS else ()))
        ui = np.array([actuators[j.index()].input_start() for j in joints], dtype=int)
        out[name] = Resource(
            name=name,
            model_instance=instance,
            joint_names=resource_joint_names(name),
            position_indices=qi,
            velocity_indices=vi,
            actuator_indices=ui,
            state_indices=np.concatenate([qi, nq + vi]),
            position_lower=np.array([j.position_lower_limits()[0] for j in joints]),
            position_upper=np.array([j.position_upper_limits()[0] for j in joints]),
            velocity_limit=np.array([j.velocity_upper_limits()[0] for j in joints]),
            effort_limit=np.array([actuators[j.index()].effort_limit() for j in joints]),
            home=np.array(HOME[name], dtype=float),
            frames=resource_frames(name),
            coupled=coupled,
        )
    return out


def get_frame(plant: "MultibodyPlant", resource: Resource, frame_name: str):
    """The plant Frame called `frame_name` on `resource` ("palm", "left_camera", ...)."""
    try:
        instance_name, sdf_name = resource.frames[frame_name]
    except KeyError:
        raise KeyError(f"resource {resource.name!r} has no frame {frame_name!r}; "
                       f"known: {', '.join(resource.frames)}") from None
    return plant.GetFrameByName(sdf_name, plant.GetModelInstanceByName(instance_name))


def frame_pose(plant: "MultibodyPlant", plant_context: "Context", resource: Resource,
               frame_name: str) -> "RigidTransform":
    """X_WF: the pose in world of a named frame of `resource`."""
    return get_frame(plant, resource, frame_name).CalcPoseInWorld(plant_context)


def frame_jacobian(plant: "MultibodyPlant", plant_context: "Context", resource: Resource,
                   frame_name: str, *, kind: str = "translational",
                   p_FQ: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Jacobian of a named frame's motion with respect to the resource's joint rates.

    The task Jacobian of the control basis (J = d phi / d tau) is built from
    these: e.g. the palm's translational Jacobian for a reach, a camera's
    angular Jacobian for a saccade.

    Args:
        plant, plant_context: the plant and its context (the configuration).
        resource: the resource whose joints are the columns.
        frame_name: a frame of `resource.frames`.
        kind: "translational" (3 x n: velocity of point Q, world frame, m/s per
            rad/s), "rotational" (3 x n: angular velocity, world frame) or
            "spatial" (6 x n: [angular; translational]).
        p_FQ: the point Q in the frame F, m (translational and spatial only).

    Returns:
        The Jacobian with respect to the resource's joint rates (one column
        per actuated joint); a joint's coupled followers move with it, so
        their columns are added in, scaled by the gear ratio.
    """
    from pydrake.multibody.tree import JacobianWrtVariable

    frame = get_frame(plant, resource, frame_name)
    world = plant.world_frame()
    p = np.asarray(p_FQ, dtype=float).reshape(3, 1)
    if kind == "translational":
        J = plant.CalcJacobianTranslationalVelocity(
            plant_context, JacobianWrtVariable.kV, frame, p, world, world)
    elif kind == "rotational":
        J = plant.CalcJacobianAngularVelocity(
            plant_context, JacobianWrtVariable.kV, frame, world, world)
    elif kind == "spatial":
        J = plant.CalcJacobianSpatialVelocity(
            plant_context, JacobianWrtVariable.kV, frame, p, world, world)
    else:
        raise ValueError(f"kind must be translational, rotational or spatial, got {kind!r}")
    out = J[:, resource.velocity_indices].copy()
    for v_follower, column, ratio in resource.coupled:
        out[:, column] += ratio * J[:, v_follower]
    return out


def get_positions(plant: "MultibodyPlant", plant_context: "Context",
                  resource: Resource) -> np.ndarray:
    """The resource's joint positions, rad."""
    return plant.GetPositions(plant_context)[resource.position_indices]


def set_positions(plant: "MultibodyPlant", plant_context: "Context", resource: Resource,
                  q: Sequence[float]) -> None:
    """Sets the resource's joint positions (and their coupled followers), zero velocity."""
    q = np.asarray(q, dtype=float)
    if q.shape != (resource.size,):
        raise ValueError(f"{resource.name}: expected {resource.size} positions, got shape {q.shape}")
    instance = resource.model_instance
    for name, value in zip(resource.joint_names, q):
        joint = plant.GetJointByName(name, instance)
        joint.set_angle(plant_context, float(value))
        joint.set_angular_rate(plant_context, 0.0)
    if resource.name in HANDS:
        values = dict(zip(resource.joint_names, q))
        for follower, leader, ratio, offset in HAND_COUPLERS:
            joint = plant.GetJointByName(follower, instance)
            joint.set_angle(plant_context, ratio * values[leader] + offset)
            joint.set_angular_rate(plant_context, 0.0)


def fingertip_forces(contacts: Iterable[tuple[int, int, Sequence[float]]],
                     fingertip_bodies: Sequence[int]) -> np.ndarray:
    """Net contact force on each fingertip body (the load-cell readings), world frame.

    Args:
        contacts: (body_a, body_b, f_Bc_W) for each contact: f_Bc_W is the force
            on body B at the contact point, N (world frame); body A feels -f.
        fingertip_bodies: body indices of the three fingertips, in order.

    Returns:
        A 9-vector [f1; f2; f3], N. Non-finite contact forces are ignored (a
        NaN reading never leaves the sensor; see docs/robot_model.md).
    """
    tips = {int(b): k for k, b in enumerate(fingertip_bodies)}
    out = np.zeros((len(fingertip_bodies), 3))
    for body_a, body_b, f in contacts:
        f = np.asarray(f, dtype=float).reshape(3)
        if not np.all(np.isfinite(f)):
            continue
        if int(body_b) in tips:
            out[tips[int(body_b)]] += f
        if int(body_a) in tips:
            out[tips[int(body_a)]] -= f
    return out.reshape(-1)


# ---------------------------------------------------------------------------
# Motor units (the paper's H and G, Fig. 1): gains and the reference filter.
# ---------------------------------------------------------------------------

# Joint PD gains (kp in N m/rad, kd in N m s/rad) for the plant's implicit PD
# actuators. Rule (docs/robot_model.md): critically damped at 20 rad/s about
# the home posture, kp = w^2 m, kd = 2 w m, with m the joint's diagonal mass
# matrix entry at home floored at 0.01 kg m^2 (arm, head) or 0.002 kg m^2
# (fingers) so that the wrist and fingers are not left limp.
PD_GAINS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "arm": ((500.0, 600.0, 150.0, 120.0, 6.0, 9.0, 4.0),
            (50.0, 60.0, 15.0, 12.0, 0.6, 0.9, 0.4)),
    "hand": ((0.8, 0.8, 0.8, 0.8), (0.08, 0.08, 0.08, 0.08)),
    # pan, tilt, left and right vergence (the eyes' own inertia is far below
    # the floor, so vergence gets the floored gains too).
    "head": ((4.0, 4.0, 4.0, 4.0), (0.4, 0.4, 0.4, 0.4)),
}


def pd_gains(resource: str) -> tuple[np.ndarray, np.ndarray]:
    """(kp, kd) arrays for a resource's actuated joints, in command order."""
    kind = "arm" if resource in ARMS else "hand" if resource in HANDS else "head"
    if resource not in RESOURCE_NAMES:
        raise KeyError(f"unknown resource {resource!r}")
    kp, kd = PD_GAINS[kind]
    return np.array(kp), np.array(kd)


def reference_filter(home: Sequence[float], bandwidth: float, period: float):
    """Matrices of the motor unit's discrete reference filter (an affine system).

    The commanded position u (rad) drives a critically damped second-order
    reference, sampled every `period` (s) and discretised exactly:

        q_d'' = w^2 (u - q_d) - 2 w q_d',      w = `bandwidth` (rad/s)

    The filter's output is the PD actuators' desired state [q_d; v_d], with
    v_d = q_d' the reference's own rate. A step command so becomes a smooth
    reference whose velocity starts at zero and peaks at w * step / e, instead
    of the unbounded spike a finite difference of the step would give; the
    reference reaches 1 % of the step after 6.64 / w s. The state is
    [q_d - home; v_d], so the default (zero) state is the home posture at rest.
    Nothing passes straight through (D = 0), so the filter breaks algebraic
    loops between controllers and the plant.

    Returns:
        (A, B, f0, C, D, y0) for pydrake's AffineSystem (state size 2n).
    """
    from scipy.linalg import expm

    home = np.asarray(home, dtype=float)
    n = home.size
    if not (bandwidth > 0.0 and period > 0.0):
        raise ValueError("bandwidth and period must be > 0")
    w = float(bandwidth)
    Ac = np.array([[0.0, 1.0], [-w * w, -2.0 * w]])
    Bc = np.array([[0.0], [w * w]])
    Ad = expm(Ac * period)
    Bd = np.linalg.solve(Ac, (Ad - np.eye(2)) @ Bc)  # exact zero-order-hold input
    eye = np.eye(n)
    A = np.kron(Ad, eye)
    B = np.kron(Bd, eye)
    f0 = -B @ home
    C = np.eye(2 * n)
    D = np.zeros((2 * n, n))
    y0 = np.concatenate([home, np.zeros(n)])
    return A, B, f0, C, D, y0
