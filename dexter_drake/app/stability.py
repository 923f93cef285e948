"""Stability of every controller and composite of the control basis, with Drake's tools.

For each controller (saccade, track, reach, touch) and each composite
(SEARCHTRACK = saccade ◁ track, REACHTOUCH = reach ◁ touch) a closed loop is
built from the very systems the robot runs (`Controller`, `ResourceKinematics`,
`PrioritizedComposite`) plus a model of what lies between them on the robot:
the motor units and reference integration (`MotorUnitModel`: q_ref
integrates delta_tau, q lags q_ref as the 1 kHz PD does), the camera model in
place of rendering (`TargetProjection`) and a compliant ball in place of the
contact physics (`SphereContactModel`). Kinematics are Dexter's own SDF models.

Two checks per loop:

1. Linearisation. The loop is scalar-converted to AutoDiffXd and linearised
   with `pydrake.systems.primitives.Linearize` at its attractor. The task
   modes are the eigenvalues of the part of A observable from the task error
   (a redundant arm's self-motions are neutral, eigenvalue 1, and not part of
   the task). margin = 1 - spectral radius of the task modes (> 0: stable).
2. phi as a Lyapunov function. Where the loop is polynomial (saccade: joint
   space, no kinematics) an explicit sum-of-squares program proves
   phi(q + delta(q)) - phi(q) <= -eps |q - q*|^2 (Clarabel, else SCS/CSDP).
   Elsewhere (trigonometric kinematics, the camera's perspective division,
   contact) a dense sampled check of phi(q + delta(q)) < phi(q) over the
   workspace, with the motor units ideal (q = q_ref, since the 1 kHz PD settles
   within a control period).

Verdict: "unstable" if a task mode lies outside the unit circle, "stable" if
all lie inside and the Lyapunov check passes, "not proven" otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np

from dexter_drake import control_basis, perception, potentials
from dexter_drake.resources import ARM_JOINTS, HAND_COUPLERS, HAND_JOINTS, HEAD_JOINTS

# The motor units' reference filter (systems.motor_units: critically damped,
# second order) dominates their lag; the 1 kHz PD under it is lumped into it.
from dexter_drake.systems.motor_units import DEFAULT_REFERENCE_BANDWIDTH as MOTOR_BANDWIDTH  # noqa: E402
DEFAULT_SAMPLES = 400
RATIO = 0.5


@dataclasses.dataclass
class StabilityResult:
    """One row of the stability report.

    Attributes:
        controller: the controller's or composite's name.
        method: how stability was established.
        stable: True only when the verdict is "stable".
        verdict: "stable", "not proven" or "unstable".
        margin: 1 - spectral radius of the linearised task modes.
        region: where the Lyapunov condition was checked.
        eigenvalues: task-mode eigenvalues of the linearisation, [re, im].
        details: numbers behind the verdict.
    """

    controller: str
    method: str
    stable: bool
    verdict: str
    margin: float | None
    region: str
    eigenvalues: list[list[float]]
    details: dict

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


# ----------------------------------------------------------------------------------------------
# Shared pieces.
# ----------------------------------------------------------------------------------------------

def _verdict(rho: float, lyapunov_ok: bool) -> str:
    if not math.isfinite(rho):
        return "not proven"  # no attractor to linearise at
    if rho > 1.0 + 1e-9:
        return "unstable"
    if rho < 1.0 - 1e-9 and lyapunov_ok:
        return "stable"
    return "not proven"


def task_modes(A: np.ndarray, C: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Eigenvalues of the part of x+ = A x observable from y = C x.

    The unobservable subspace ker(O) is A-invariant; in an orthonormal basis
    [V_o, V_u] with V_o spanning its complement, A is block triangular and
    V_o^T A V_o carries the observable modes.
    """
    n = A.shape[0]
    O = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(n)])
    _, s, Vt = np.linalg.svd(O)
    rank = int(np.sum(s > tol * max(1.0, s[0])))
    Vo = Vt[:rank].T
    return np.linalg.eigvals(Vo.T @ A @ Vo)


def _linearise(diagram, context, output_port_index: int, rows: slice | None = None,
               output_map: Callable[[np.ndarray], np.ndarray] | None = None):
    from pydrake.systems.framework import InputPortSelection, OutputPortIndex
    from pydrake.systems.primitives import Linearize

    lin = Linearize(diagram, context, input_port_index=InputPortSelection.kNoInput,
                    output_port_index=OutputPortIndex(output_port_index), equilibrium_check_tolerance=1e-5)
    A, C = lin.A(), lin.C()
    if rows is not None:
        C = C[rows]
    if output_map is not None:
        C = output_map(C)
    modes = task_modes(A, C)
    return A, modes


def _head_task_modes(builder, proj, motor, q_a) -> np.ndarray:
    """Builds a head loop whose output is both images' centroids, linearises it at q_a
    (rad) and returns the eigenvalues of the modes that output observes."""
    from pydrake.systems.primitives import Multiplexer

    blobs = builder.AddSystem(Multiplexer([perception.BLOB_SIZE, perception.BLOB_SIZE]))
    builder.Connect(proj.GetOutputPort("left_blob"), blobs.get_input_port(0))
    builder.Connect(proj.GetOutputPort("right_blob"), blobs.get_input_port(1))
    builder.ExportOutput(blobs.get_output_port(), "blobs")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    motor.set_positions(motor.GetMyMutableContextFromRoot(context), q_a)
    uv = [perception.BLOB_U, perception.BLOB_V]
    rows = uv + [perception.BLOB_SIZE + k for k in uv]
    _, modes = _linearise(diagram, context, 0, output_map=lambda C: C[rows])
    return modes


def _eig_list(modes: np.ndarray) -> list[list[float]]:
    order = np.argsort(-np.abs(modes))
    return [[float(np.real(m)), float(np.imag(m))] for m in modes[order]]


def _plant(models: Sequence[tuple[str, str, str | None]], welds: Callable):
    """A kinematic MultibodyPlant of Dexter parts: (sdf file, instance name, poses)."""
    from pydrake.multibody.plant import MultibodyPlant

    from dexter_drake.dexter_model import make_parser, sdf_text

    plant = MultibodyPlant(0.0)
    parser = make_parser(plant)
    for filename, name, poses in models:
        parser.AddModelsFromString(sdf_text(filename, name, poses), "sdf")
    welds(plant)
    plant.Finalize()
    return plant


def _couplings():
    from dexter_drake.systems.controllers import Coupling

    return [Coupling(f, l, g, o) for f, l, g, o in HAND_COUPLERS]


def _tip_points(instance: str):
    from dexter_drake.systems.controllers import FramePoint

    return [FramePoint(f"tip{i}", f"finger{i}_tip", instance, (0.0, 0.0, 0.006)) for i in (1, 2, 3)]


def _reduced_descent(evaluate: Callable[[np.ndarray], tuple[bool, float, np.ndarray]],
                     samples: Sequence[np.ndarray], phi_floor: float):
    """Sampled check of phi(q + delta(q)) < phi(q) on the reduced loop (q = q_ref).

    Returns (ok, worst relative change, samples used).
    """
    worst = -math.inf
    used = 0
    for q in samples:
        defined, phi, delta = evaluate(q)
        if not defined or phi <= phi_floor:
            continue
        defined2, phi2, _ = evaluate(q + delta)
        if not defined2:
            continue
        used += 1
        worst = max(worst, (phi2 - phi) / phi)
    return used > 0 and worst < 0.0, worst, used


def _open_loop(build: Callable) -> Callable[[np.ndarray], tuple[bool, float, np.ndarray]]:
    """q -> (defined, phi, delta_tau) of a controller and its kinematics, for sampled checks.

    `build(builder)` adds the systems and returns (kinematics, controller).
    """
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    kin, ctrl, *contact = build(builder)
    builder.ExportInput(kin.get_input_port(), "q")
    for port in ("delta_tau", "phi", "defined"):
        builder.ExportOutput(ctrl.GetOutputPort(port), port)
    return _evaluator(builder, contact)


def _evaluator(builder, contact):
    if contact:
        builder.ExportOutput(contact[0].get_output_port(), "forces")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    ports = [diagram.GetOutputPort(p) for p in ("defined", "phi", "delta_tau")]

    def evaluate(q):
        diagram.get_input_port(0).FixValue(context, q)
        return (ports[0].Eval(context)[0] > 0.5, float(ports[1].Eval(context)[0]), np.array(ports[2].Eval(context)))

    def all_in_contact(q, threshold: float = potentials.TouchParameters().contact_threshold) -> bool:
        diagram.get_input_port(0).FixValue(context, q)
        f = np.asarray(diagram.GetOutputPort("forces").Eval(context)).reshape(-1, 3)
        return bool(np.all(np.linalg.norm(f, axis=1) > threshold))

    evaluate.all_in_contact = all_in_contact
    return evaluate


def _sampled(build_for: Callable, pairs, phi_floor: float):
    """Runs `_reduced_descent` over (q, target) pairs; returns (ok, worst, used)."""
    worst, used = -math.inf, 0
    for q, target in pairs:
        _, worst_k, used_k = _reduced_descent(_open_loop(lambda b, t=target: build_for(b, t)), [q], phi_floor)
        if used_k:
            used += used_k
            worst = max(worst, worst_k)
    return used > 0 and worst < 0.0, worst, used


# ----------------------------------------------------------------------------------------------
# Saccade: polynomial, so an explicit SOS program.
# ----------------------------------------------------------------------------------------------

def saccade_law(gains=None, target=(0.3, -0.4)):
    from dexter_drake.systems.controllers import SaccadeLaw

    kw = {} if gains is None else {"gains": gains}
    return SaccadeLaw(len(HEAD_JOINTS), retarget=False, target=target, **kw)


def sos_descent(law, target: np.ndarray, eps: float = 1e-6) -> tuple[bool, str]:
    """SOS proof that phi decreases along the saccade's (unsaturated) reduced loop.

    Builds phi(q + delta(q)) - phi(q) symbolically from the law itself and asks
    a conic solver for a Gram matrix certifying -(that) - eps |e|^2 is SOS.
    Returns (proved, solver name).
    """
    from pydrake.solvers import ClarabelSolver, CsdpSolver, MathematicalProgram, ScsSolver

    target = np.asarray(target, dtype=float)
    if target.shape == (2,):  # (pan, tilt): the law holds the vergence at its own target
        target = np.concatenate([target, law.vergence_target])
    prog = MathematicalProgram()
    e = prog.NewIndeterminates(len(target), "e")
    # numpy warns spuriously when its ufuncs meet symbolic objects; the algebra is exact.
    with np.errstate(invalid="ignore"):
        q = target + e
        defined, phi, grad, J = law.evaluate({"sigma": q}, np.zeros(0))
        g = law.gains
        delta = control_basis.controller_increment(J, grad, g.gain, g.damping, None)
        phi_next = potentials.saccade_potential(q + delta, target)[0]
    prog.AddSosConstraint((-(phi_next - phi) - eps * sum(v * v for v in e)).Expand())
    for solver in (ClarabelSolver(), ScsSolver(), CsdpSolver()):
        if solver.available() and solver.enabled():
            result = solver.Solve(prog)
            return bool(result.is_success()), solver.solver_id().name()
    return False, "none"


def analyse_saccade(gains=None, samples: int | None = None) -> StabilityResult:
    """saccade(sigma=head_joints, tau=head): Linearize + explicit SOS (`samples` is unused)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dexter_drake.systems.controllers import HEAD_CONTROL_PERIOD as CONTROL_PERIOD
    from dexter_drake.systems.controllers import Controller, MotorUnitModel

    target = np.array([0.3, -0.4])
    law = saccade_law(gains, target)
    attractor = np.concatenate([target, law.vergence_target])
    builder = DiagramBuilder()
    ctrl = builder.AddSystem(Controller(law, CONTROL_PERIOD))
    motor = builder.AddSystem(MotorUnitModel(law.n, CONTROL_PERIOD, MOTOR_BANDWIDTH))
    builder.Connect(builder.AddSystem(ConstantVectorSource([1.0])).get_output_port(), ctrl.GetInputPort("enable"))
    builder.Connect(motor.GetOutputPort("position_measured"), ctrl.GetInputPort("sigma"))
    builder.Connect(ctrl.GetOutputPort("delta_tau"), motor.GetInputPort("delta_tau"))
    builder.ExportOutput(motor.GetOutputPort("position_measured"), "q")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    motor.set_positions(motor.GetMyMutableContextFromRoot(context), attractor)
    _, modes = _linearise(diagram, context, 0)
    rho = float(np.max(np.abs(modes)))
    proved, solver = sos_descent(law, attractor)
    g = law.gains
    step = math.inf if g.max_step is None else g.max_step / (g.gain / (1.0 + g.damping ** 2))
    return StabilityResult(
        controller=law.name, method=f"Linearize + SOS ({solver})", stable=_verdict(rho, proved) == "stable",
        verdict=_verdict(rho, proved), margin=1.0 - rho,
        region=f"global in the unsaturated zone |q - q*|_inf <= {step:.3g} rad; saturation only shortens steps",
        eigenvalues=_eig_list(modes), details={"sos_proved": proved, "spectral_radius": rho})


# ----------------------------------------------------------------------------------------------
# Track: head kinematics + camera model.
# ----------------------------------------------------------------------------------------------

def _head_plant():
    from pydrake.math import RigidTransform

    from dexter_drake.scenario import Layout
    from dexter_drake.dexter_model import head_pose_overrides

    poses = head_pose_overrides(Layout())

    def weld(plant):
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("head_base"),
                         RigidTransform([0.0, 0.0, 1.5]))

    return _plant([("bisight_head.sdf", "head", poses)], weld)


def _head_kinematics(plant):
    from dexter_drake.systems.controllers import FramePoint, ResourceKinematics

    return ResourceKinematics(plant, HEAD_JOINTS, [FramePoint("left_camera", "left_camera"),
                                                   FramePoint("right_camera", "right_camera")])


def camera_model() -> perception.CameraModel:
    from dexter_drake.scenario import Cameras

    c = Cameras()
    return perception.CameraModel(c.width, c.height, c.fov_y)


def track_law(gains=None):
    from dexter_drake.systems.controllers import TrackLaw

    kw = {} if gains is None else {"gains": gains}
    return TrackLaw(len(HEAD_JOINTS), camera_model(), **kw)


def _wire_track(builder, kin, ctrl, proj):
    for s in ("left", "right"):
        builder.Connect(kin.GetOutputPort(f"{s}_camera_pose"), proj.GetInputPort(f"{s}_camera_pose"))
        builder.Connect(kin.GetOutputPort(f"{s}_camera_pose"), ctrl.GetInputPort(f"{s}_camera_pose"))
        builder.Connect(kin.GetOutputPort(f"{s}_camera_jacobian"), ctrl.GetInputPort(f"{s}_camera_jacobian"))
        builder.Connect(proj.GetOutputPort(f"{s}_blob"), ctrl.GetInputPort(f"{s}_sigma"))
    builder.Connect(proj.GetOutputPort("stereo"), ctrl.GetInputPort("stereo_sigma"))


# The head's attractor for the track analyses: pan, tilt and a symmetric vergence
# whose optical axes meet 0.8 m ahead (the target is put there: centred in both images).
HEAD_ATTRACTOR = np.array([0.2, -0.5, math.atan(0.11 / 0.8), math.atan(0.11 / 0.8)])


def _centred_target(plant, q: np.ndarray) -> np.ndarray:
    """The fixation point at head pose q: where the two optical axes meet (midpoint of
    their closest approach), so a target there is centred in both images."""
    context = plant.CreateDefaultContext()
    for name, value in zip(HEAD_JOINTS, q):
        plant.GetJointByName(name).set_angle(context, value)
    cam = camera_model()
    X = [plant.GetFrameByName(f"{s}_camera").CalcPoseInWorld(context).GetAsMatrix4() for s in ("left", "right")]
    c = cam.principal_point
    p, gap = perception.triangulate(c, c, X[0], X[1], cam)
    if not (np.all(np.isfinite(p)) and gap < 1e-6):
        raise ValueError(f"the optical axes do not meet at head pose {q}")
    return p


def _head_samples(plant, count: int, seed: int):
    """Random (q, target) pairs with the target visible in both cameras."""
    from dexter_drake.qlearning import rng_stream

    rng = rng_stream(seed, 3)
    cam = camera_model()
    lo = np.array([plant.GetJointByName(j).position_lower_limits()[0] for j in HEAD_JOINTS])
    hi = np.array([plant.GetJointByName(j).position_upper_limits()[0] for j in HEAD_JOINTS])
    context = plant.CreateDefaultContext()
    out = []
    while len(out) < count:
        q = rng.uniform(lo + 0.1, hi - 0.1)
        for name, value in zip(HEAD_JOINTS, q):
            plant.GetJointByName(name).set_angle(context, value)
        XL = plant.GetFrameByName("left_camera").CalcPoseInWorld(context)
        depth = rng.uniform(0.5, 1.6)
        uv = rng.uniform([20, 20], [cam.width - 20, cam.height - 20])
        target = XL.multiply(cam.ray(uv) * depth)
        XR = plant.GetFrameByName("right_camera").CalcPoseInWorld(context)
        p_R = XR.inverse().multiply(target)
        uv_R = cam.project(p_R)
        if p_R[2] > 0.1 and 0 <= uv_R[0] < cam.width and 0 <= uv_R[1] < cam.height:
            out.append((q, target))
    return out


def analyse_track(gains=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> StabilityResult:
    """track(sigma=left_image+right_image, tau=head): Linearize + sampled Lyapunov."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dexter_drake.systems.controllers import HEAD_CONTROL_PERIOD as CONTROL_PERIOD
    from dexter_drake.systems.controllers import Controller, MotorUnitModel
    from dexter_drake.systems.perception import TargetProjection

    plant = _head_plant()
    law = track_law(gains)
    q_a = HEAD_ATTRACTOR
    target = _centred_target(plant, q_a)

    def build(builder, target, closed: bool):
        kin = builder.AddSystem(_head_kinematics(plant))
        ctrl = builder.AddSystem(Controller(law, CONTROL_PERIOD))
        proj = builder.AddSystem(TargetProjection(camera_model(), target))
        builder.Connect(builder.AddSystem(ConstantVectorSource([1.0])).get_output_port(), ctrl.GetInputPort("enable"))
        _wire_track(builder, kin, ctrl, proj)
        return kin, ctrl, proj

    builder = DiagramBuilder()
    kin, ctrl, proj = build(builder, target, True)
    motor = builder.AddSystem(MotorUnitModel(law.n, CONTROL_PERIOD, MOTOR_BANDWIDTH))
    builder.Connect(motor.GetOutputPort("position_measured"), kin.get_input_port())
    builder.Connect(ctrl.GetOutputPort("delta_tau"), motor.GetInputPort("delta_tau"))
    # The task output: both images' centroids (each vergence is seen only in its own image).
    modes = _head_task_modes(builder, proj, motor, q_a)
    rho = float(np.max(np.abs(modes)))

    def build_open(b, tgt):
        kin, ctrl, _ = build(b, tgt, False)
        return kin, ctrl

    ok, worst, used = _sampled(build_open, _head_samples(plant, samples, seed), 1e-3)
    verdict = _verdict(rho, ok)
    return StabilityResult(
        controller=law.name, method="Linearize + sampled Lyapunov", stable=verdict == "stable", verdict=verdict,
        margin=1.0 - rho,
        region=f"{used} random (head pose, target) pairs: pan, tilt and both vergences within limits, "
               f"target 0.5-1.6 m, in both images",
        eigenvalues=_eig_list(modes), details={"worst_relative_dphi": worst, "spectral_radius": rho})


# ----------------------------------------------------------------------------------------------
# Reach: WAM kinematics (+ the hand for its palm frame).
# ----------------------------------------------------------------------------------------------

REACH_POSTURE = np.array([0.3, 0.6, 0.0, 1.6, 0.0, 0.4, 0.0])


def _arm_hand_plant():
    def weld(plant):
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
        plant.WeldFrames(plant.GetFrameByName("flange"), plant.GetFrameByName("palm"))

    return _plant([("wam7.sdf", "right_arm", None), ("bh8.sdf", "right_hand", None)], weld)


def reach_law(gains=None, approach=None):
    """The reach law as the control layer runs it: position and palm approach direction."""
    from dexter_drake.systems.controllers import ReachLaw

    kw = {} if gains is None else {"gains": gains}
    return ReachLaw(len(ARM_JOINTS), approach=approach, **kw)


def _palm_target(plant, q):
    """(palm-face position, palm approach axis) at arm posture q: a reachable reach target."""
    X = _fk_pose_frame(plant, "palm_face", q)
    return X.translation(), X.rotation().matrix()[:, 2]


def _arm_kinematics(plant):
    from dexter_drake.systems.controllers import FramePoint, ResourceKinematics

    return ResourceKinematics(plant, ARM_JOINTS, [FramePoint("hand", "palm_face", "right_hand")],
                              model_instance="right_arm")


def _fk(plant, frame: str, instance: str, joints: Sequence[str], q: np.ndarray, offset=(0, 0, 0)):
    context = plant.CreateDefaultContext()
    inst = plant.GetModelInstanceByName("right_arm")
    for name, value in zip(joints, q):
        plant.GetJointByName(name, inst).set_angle(context, value)
    return plant.GetFrameByName(frame, plant.GetModelInstanceByName(instance)).CalcPoseInWorld(
        context).multiply(np.asarray(offset, dtype=float))


def _stereo_source(builder, target):
    from pydrake.systems.primitives import ConstantVectorSource

    s = np.zeros(perception.STEREO_SIZE)
    s[perception.STEREO_FOUND], s[perception.STEREO_X] = 1.0, target
    return builder.AddSystem(ConstantVectorSource(s))


def _arm_samples(plant, count: int, seed: int):
    from dexter_drake.qlearning import rng_stream

    rng = rng_stream(seed, 4)
    inst = plant.GetModelInstanceByName("right_arm")
    lo = np.array([plant.GetJointByName(j, inst).position_lower_limits()[0] for j in ARM_JOINTS])
    hi = np.array([plant.GetJointByName(j, inst).position_upper_limits()[0] for j in ARM_JOINTS])
    out = []
    for _ in range(count):
        q = rng.uniform(lo + 0.05, hi - 0.05)
        q_target = rng.uniform(lo + 0.05, hi - 0.05)  # the target: a reachable pose
        out.append((q, _palm_target(plant, q_target)))
    return out


def analyse_reach(gains=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> StabilityResult:
    """reach(sigma=stereo, tau=right_arm): Linearize + sampled Lyapunov over the workspace."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dexter_drake.systems.controllers import ARM_CONTROL_PERIOD as CONTROL_PERIOD
    from dexter_drake.systems.controllers import Controller, MotorUnitModel

    plant = _arm_hand_plant()
    target = _palm_target(plant, REACH_POSTURE)
    law = reach_law(gains, target[1])

    def build(builder, target):
        kin = builder.AddSystem(_arm_kinematics(plant))
        ctrl = builder.AddSystem(Controller(reach_law(gains, target[1]), CONTROL_PERIOD))
        builder.Connect(builder.AddSystem(ConstantVectorSource([1.0])).get_output_port(), ctrl.GetInputPort("enable"))
        builder.Connect(_stereo_source(builder, target[0]).get_output_port(), ctrl.GetInputPort("sigma"))
        builder.Connect(kin.GetOutputPort("hand_pose"), ctrl.GetInputPort("hand_pose"))
        builder.Connect(kin.GetOutputPort("hand_jacobian"), ctrl.GetInputPort("hand_jacobian"))
        return kin, ctrl

    builder = DiagramBuilder()
    kin, ctrl = build(builder, target)
    motor = builder.AddSystem(MotorUnitModel(law.n, CONTROL_PERIOD, MOTOR_BANDWIDTH))
    builder.Connect(motor.GetOutputPort("position_measured"), kin.get_input_port())
    builder.Connect(ctrl.GetOutputPort("delta_tau"), motor.GetInputPort("delta_tau"))
    builder.ExportOutput(kin.GetOutputPort("hand_pose"), "hand_pose")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    motor.set_positions(motor.GetMyMutableContextFromRoot(context), REACH_POSTURE)
    _, modes = _linearise(diagram, context, 0, slice(0, 3))
    rho = float(np.max(np.abs(modes)))

    ok, worst, used = _sampled(build, _arm_samples(plant, samples, seed), 1e-8)
    verdict = _verdict(rho, ok)
    return StabilityResult(
        controller=law.name, method="Linearize + sampled Lyapunov", stable=verdict == "stable", verdict=verdict,
        margin=1.0 - rho,
        region=f"{used} random (arm pose, reachable palm position + approach) pairs over the joint limits",
        eigenvalues=_eig_list(modes), details={"worst_relative_dphi": worst, "spectral_radius": rho})


# ----------------------------------------------------------------------------------------------
# Touch: BarrettHand kinematics + a compliant ball.
# ----------------------------------------------------------------------------------------------

TOUCH_OPEN = np.array([0.0, 0.0, 0.0, 0.0])
BALL_IN_HAND = (0.0, 0.0, 0.13)  # m, in the palm frame (a 4 cm ball resting near the palm face)
BALL_RADIUS = 0.04
TIP_RADIUS = 0.0085
CONTACT_STIFFNESS = 2000.0  # N/m, also the touch law's estimate


def touch_law(gains=None, n_base: int = 0, base_weight: float | None = None):
    """touch on the right hand; with `base_weight` it also moves the arm (drive_base)."""
    from dexter_drake.systems.controllers import TouchLaw

    kw = {} if gains is None else {"gains": gains}
    if base_weight is not None:
        kw.update(drive_base=True, base_weight=base_weight, tau="right_hand+right_arm")
    return TouchLaw(len(HAND_JOINTS), closing_joints=[1, 2, 3], n_base=n_base, **kw)


def _hand_plant():
    def weld(plant):
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("palm"))

    return _plant([("bh8.sdf", "right_hand", None)], weld)


def _hand_kinematics(plant, base_joints=(), base_model_instance=None):
    from dexter_drake.systems.controllers import ResourceKinematics

    return ResourceKinematics(plant, HAND_JOINTS, _tip_points("right_hand"), _couplings(),
                              model_instance="right_hand", base_joints=base_joints,
                              base_model_instance=base_model_instance)


def _wire_touch(builder, kin, ctrl, contact):
    for i in (1, 2, 3):
        builder.Connect(kin.GetOutputPort(f"tip{i}_pose"), contact.GetInputPort(f"tip{i}_pose"))
        builder.Connect(kin.GetOutputPort(f"tip{i}_jacobian"), ctrl.GetInputPort(f"tip{i}_jacobian"))
        if ctrl.HasInputPort(f"tip{i}_base_jacobian"):
            builder.Connect(kin.GetOutputPort(f"tip{i}_base_jacobian"), ctrl.GetInputPort(f"tip{i}_base_jacobian"))
    builder.Connect(contact.get_output_port(), ctrl.GetInputPort("sigma"))


def _magnitude_rows(forces: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Maps the Jacobian of the 9 force components to that of the 3 magnitudes (the task)."""
    normals = forces.reshape(3, 3) / np.linalg.norm(forces.reshape(3, 3), axis=1, keepdims=True)
    return lambda C: np.vstack([normals[i] @ C[3 * i:3 * i + 3] for i in range(3)])


def _settle(diagram, context, seconds: float):
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(diagram, context)
    simulator.Initialize()
    simulator.AdvanceTo(context.get_time() + seconds)


def analyse_touch(gains=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> StabilityResult:
    """touch(sigma=fingertips, tau=right_hand): Linearize at the grip + sampled Lyapunov."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dexter_drake.qlearning import rng_stream
    from dexter_drake.systems.controllers import ARM_CONTROL_PERIOD as CONTROL_PERIOD
    from dexter_drake.systems.controllers import Controller, MotorUnitModel, SphereContactModel

    plant = _hand_plant()
    law = touch_law(gains)

    def build(builder):
        kin = builder.AddSystem(_hand_kinematics(plant))
        ctrl = builder.AddSystem(Controller(law, CONTROL_PERIOD))
        contact = builder.AddSystem(SphereContactModel(3, BALL_IN_HAND, BALL_RADIUS, TIP_RADIUS, CONTACT_STIFFNESS))
        builder.Connect(builder.AddSystem(ConstantVectorSource([1.0])).get_output_port(), ctrl.GetInputPort("enable"))
        _wire_touch(builder, kin, ctrl, contact)
        fan = builder.AddSystem(_Fanout(len(HAND_JOINTS)))
        builder.Connect(fan.get_output_port(), kin.get_input_port())
        builder.Connect(fan.get_output_port(), ctrl.GetInputPort("position"))
        return fan, ctrl, contact

    builder = DiagramBuilder()
    fan, ctrl, contact = build(builder)
    motor = builder.AddSystem(MotorUnitModel(law.n, CONTROL_PERIOD, MOTOR_BANDWIDTH))
    builder.Connect(motor.GetOutputPort("position_measured"), fan.get_input_port())
    builder.Connect(ctrl.GetOutputPort("delta_tau"), motor.GetInputPort("delta_tau"))
    builder.ExportOutput(contact.get_output_port(), "forces")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    motor.set_positions(motor.GetMyMutableContextFromRoot(context), _first_contact(plant, np.eye(4)))
    # The attractor is where the closing fingers meet the ball: find it by running the loop,
    # then linearise there. (A finger that started in contact with the ball could only settle nearby.)
    # The first contact is a guarded move (a finger closes until it meets the ball).
    motor_ctx = motor.GetMyMutableContextFromRoot(context)
    ctrl_ctx = ctrl.GetMyContextFromRoot(context)
    forces = np.zeros(9)
    attractor_found = False
    for _ in range(3):
        _settle(diagram, context, 4.0)
        forces = np.array(contact.get_output_port().Eval(contact.GetMyContextFromRoot(context)))
        if ctrl.GetOutputPort("defined").Eval(ctrl_ctx)[0] > 0.5:
            attractor_found = True
            break
    q_star = np.array(motor.GetOutputPort("position_measured").Eval(motor_ctx))
    motor.set_positions(motor_ctx, q_star)
    magnitudes = np.linalg.norm(forces.reshape(3, 3), axis=1)
    _settle(diagram, context, 4.0)
    forces = np.array(contact.get_output_port().Eval(contact.GetMyContextFromRoot(context)))
    q_star = np.array(motor.GetOutputPort("position_measured").Eval(motor_ctx))
    motor.set_positions(motor_ctx, q_star)
    magnitudes = np.linalg.norm(forces.reshape(3, 3), axis=1)
    if attractor_found and np.all(np.abs(magnitudes - law.params.reference_force) < 0.05):
        _, modes = _linearise(diagram, context, 0, output_map=_magnitude_rows(forces))
        rho = float(np.max(np.abs(modes)))
    else:
        modes, rho = np.array([]), math.nan

    rng = rng_stream(seed, 5)
    pairs = []
    probe = _open_loop(build)
    tries = 0
    while len(pairs) < samples and tries < 50 * samples:
        tries += 1
        q = q_star + rng.uniform(-0.15, 0.15, size=4)
        if probe.all_in_contact(q):
            pairs.append(q)
    ok, worst, used = _reduced_descent(probe, pairs, 1e-4)
    verdict = _verdict(rho, ok)
    return StabilityResult(
        controller=law.name, method="Linearize + sampled Lyapunov", stable=verdict == "stable", verdict=verdict,
        margin=1.0 - rho if math.isfinite(rho) else None,
        region=(f"{used} random hand poses within 0.15 rad of the grip with all fingertips on a "
                f"{BALL_RADIUS * 100:.0f} cm compliant ball (k = {CONTACT_STIFFNESS:.0f} N/m)"),
        eigenvalues=_eig_list(modes),
        details={"worst_relative_dphi": worst, "spectral_radius": rho, "grip": q_star.tolist(),
                 "forces_at_grip": magnitudes.tolist()})


# ----------------------------------------------------------------------------------------------
# Composites.
# ----------------------------------------------------------------------------------------------

def analyse_searchtrack(samples: int = DEFAULT_SAMPLES // 4, seed: int = 0) -> StabilityResult:
    """SEARCHTRACK = saccade ◁ track on the head: Linearize + sampled descent of phi_track."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dexter_drake.systems.controllers import HEAD_CONTROL_PERIOD as CONTROL_PERIOD
    from dexter_drake.systems.controllers import (
        HEAD_NULLSPACE_DAMPING, Controller, LevelSpec, MotorUnitModel, PrioritizedComposite)
    from dexter_drake.systems.perception import TargetProjection

    plant = _head_plant()
    track, saccade = track_law(), saccade_law(target=(-0.5, -0.2))
    q_a = HEAD_ATTRACTOR
    n = len(HEAD_JOINTS)

    def build(builder, target):
        kin = builder.AddSystem(_head_kinematics(plant))
        c_track = builder.AddSystem(Controller(track, CONTROL_PERIOD))
        c_sacc = builder.AddSystem(Controller(saccade, CONTROL_PERIOD))
        proj = builder.AddSystem(TargetProjection(camera_model(), target))
        one = builder.AddSystem(ConstantVectorSource([1.0]))
        builder.Connect(one.get_output_port(), c_track.GetInputPort("enable"))
        builder.Connect(one.get_output_port(), c_sacc.GetInputPort("enable"))
        _wire_track(builder, kin, c_track, proj)
        cols = tuple(range(n))
        comp = builder.AddSystem(PrioritizedComposite(n, [LevelSpec("track", track.m, cols),
                                                          LevelSpec("saccade", saccade.m, cols)],
                                                      nullspace_damping=HEAD_NULLSPACE_DAMPING))
        for name, c in (("track", c_track), ("saccade", c_sacc)):
            builder.Connect(c.GetOutputPort("delta_tau"), comp.GetInputPort(f"{name}_delta_tau"))
            builder.Connect(c.GetOutputPort("task_jacobian"), comp.GetInputPort(f"{name}_task_jacobian"))
            builder.Connect(c.GetOutputPort("defined"), comp.GetInputPort(f"{name}_defined"))
        return kin, c_track, c_sacc, comp, proj

    target = _centred_target(plant, q_a)
    builder = DiagramBuilder()
    kin, c_track, c_sacc, comp, proj = build(builder, target)
    motor = builder.AddSystem(MotorUnitModel(n, CONTROL_PERIOD, MOTOR_BANDWIDTH))
    builder.Connect(motor.GetOutputPort("position_measured"), kin.get_input_port())
    builder.Connect(motor.GetOutputPort("position_measured"), c_sacc.GetInputPort("sigma"))
    builder.Connect(comp.get_output_port(), motor.GetInputPort("delta_tau"))
    # The task output: both images' centroids, as for track. Fixating configurations
    # form a curve (pan and the eyes' conjugate turn are redundant): motion along it
    # leaves both images unchanged, a self-motion that is not part of the task.
    modes = _head_task_modes(builder, proj, motor, q_a)
    rho = float(np.max(np.abs(modes)))

    def build_open(b, tgt):
        kin, c_track, c_sacc, comp, _ = build(b, tgt)
        fan = b.AddSystem(_Fanout(n))
        b.Connect(fan.get_output_port(), kin.get_input_port())
        b.Connect(fan.get_output_port(), c_sacc.GetInputPort("sigma"))
        return _CompositeHandle(fan, c_track, comp)

    worst, used = -math.inf, 0
    for q, tgt in _head_samples(plant, samples, seed):
        evaluate = _open_loop_composite(lambda b, t=tgt: build_open(b, t))
        _, worst_k, used_k = _reduced_descent(evaluate, [q], 1e-3)
        if used_k:
            used += used_k
            worst = max(worst, worst_k)
    ok = used > 0 and worst < 0.0
    verdict = _verdict(rho, ok)
    return StabilityResult(
        controller=f"SEARCHTRACK: {saccade.name} ◁ {track.name}", method="Linearize + sampled Lyapunov (phi_track)",
        stable=verdict == "stable", verdict=verdict, margin=1.0 - rho,
        region=f"{used} random (head pose, target) pairs, target in both images",
        eigenvalues=_eig_list(modes), details={"worst_relative_dphi": worst, "spectral_radius": rho})


def analyse_reachtouch(samples: int = DEFAULT_SAMPLES // 4, seed: int = 0, ratio: float = RATIO,
                       arm_weight: float | None = None) -> StabilityResult:
    """REACHTOUCH = reach ◁ touch on arm + hand: Linearize at the grip + sampled descent of phi_touch.

    `ratio` bounds the reach below the touch; with `arm_weight` the touch
    moves the arm too, with that weight (the schema's REACHTOUCH,
    diagrams.schema TOUCH_MOVES_ARM).
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer

    from dexter_drake.qlearning import rng_stream
    from dexter_drake.systems.controllers import ARM_CONTROL_PERIOD as CONTROL_PERIOD
    from dexter_drake.systems.controllers import (
        Controller, LevelSpec, MotorUnitModel, PrioritizedComposite, SphereContactModel)

    plant = _arm_hand_plant()
    X_palm = _fk_pose(plant, REACH_POSTURE)
    touch = touch_law(n_base=len(ARM_JOINTS), base_weight=arm_weight)
    reach = reach_law(approach=X_palm.rotation().matrix()[:, 2])
    ball = X_palm.multiply(np.asarray(BALL_IN_HAND))
    # The reach's target is where the palm face is at the grip: REACHTOUCH's attractor has both
    # potentials at rest, and the perturbed samples below set both in motion.
    reach_target = X_palm.multiply(np.array([0.0, 0.0, 0.08]))

    def build(builder, ball=ball):
        arm_kin = builder.AddSystem(_arm_kinematics(plant))
        hand_kin = builder.AddSystem(_hand_kinematics(plant, ARM_JOINTS, "right_arm"))
        c_touch = builder.AddSystem(Controller(touch, CONTROL_PERIOD))
        c_reach = builder.AddSystem(Controller(reach, CONTROL_PERIOD))
        contact = builder.AddSystem(SphereContactModel(3, ball, BALL_RADIUS, TIP_RADIUS, CONTACT_STIFFNESS))
        one = builder.AddSystem(ConstantVectorSource([1.0]))
        builder.Connect(one.get_output_port(), c_touch.GetInputPort("enable"))
        builder.Connect(one.get_output_port(), c_reach.GetInputPort("enable"))
        _wire_touch(builder, hand_kin, c_touch, contact)
        builder.Connect(_stereo_source(builder, reach_target).get_output_port(), c_reach.GetInputPort("sigma"))
        builder.Connect(arm_kin.GetOutputPort("hand_pose"), c_reach.GetInputPort("hand_pose"))
        builder.Connect(arm_kin.GetOutputPort("hand_jacobian"), c_reach.GetInputPort("hand_jacobian"))
        comp = builder.AddSystem(PrioritizedComposite(11, [LevelSpec("touch", 3, (*range(7, 11), *range(7)),
                                                                     touch.n),
                                                           LevelSpec("reach", reach.m, tuple(range(7)))], ratio=ratio))
        for name, c in (("touch", c_touch), ("reach", c_reach)):
            builder.Connect(c.GetOutputPort("delta_tau"), comp.GetInputPort(f"{name}_delta_tau"))
            builder.Connect(c.GetOutputPort("task_jacobian"), comp.GetInputPort(f"{name}_task_jacobian"))
            builder.Connect(c.GetOutputPort("defined"), comp.GetInputPort(f"{name}_defined"))
        split = builder.AddSystem(Demultiplexer([7, 4]))
        builder.Connect(split.get_output_port(0), arm_kin.get_input_port())
        builder.Connect(split.get_output_port(0), hand_kin.GetInputPort("base_position"))
        builder.Connect(split.get_output_port(1), hand_kin.GetInputPort("position"))
        builder.Connect(split.get_output_port(1), c_touch.GetInputPort("position"))
        return split, c_touch, comp, contact

    builder = DiagramBuilder()
    split, c_touch, comp, contact = build(builder)
    motor = builder.AddSystem(MotorUnitModel(11, CONTROL_PERIOD, MOTOR_BANDWIDTH))
    builder.Connect(motor.GetOutputPort("position_measured"), split.get_input_port())
    builder.Connect(comp.get_output_port(), motor.GetInputPort("delta_tau"))
    builder.ExportOutput(contact.get_output_port(), "forces")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    motor_ctx = motor.GetMyMutableContextFromRoot(context)
    motor.set_positions(motor_ctx, np.concatenate([REACH_POSTURE, _first_contact(_hand_plant(), np.eye(4))]))
    _settle(diagram, context, 12.0)
    q_star = np.array(motor.GetOutputPort("position_measured").Eval(motor_ctx))
    motor.set_positions(motor_ctx, q_star)
    forces = np.array(contact.get_output_port().Eval(contact.GetMyContextFromRoot(context)))
    magnitudes = np.linalg.norm(forces.reshape(3, 3), axis=1)
    if np.all(np.abs(magnitudes - touch.params.reference_force) < 0.05):
        _, modes = _linearise(diagram, context, 0, output_map=_magnitude_rows(forces))
        rho = float(np.max(np.abs(modes)))
    else:
        modes, rho = np.array([]), math.nan

    def build_open(b):
        split, c_touch, comp, contact = build(b)
        return _CompositeHandle(split, c_touch, comp, contact)

    evaluate = _open_loop_composite(build_open)
    rng = rng_stream(seed, 6)
    pairs, tries = [], 0
    while len(pairs) < samples and tries < 50 * samples:
        tries += 1
        q = q_star + np.concatenate([rng.uniform(-0.02, 0.02, size=7), rng.uniform(-0.15, 0.15, size=4)])
        if evaluate.all_in_contact(q):
            pairs.append(q)
    ok, worst, used = _reduced_descent(evaluate, pairs, 1e-4)
    verdict = _verdict(rho, ok)
    label = "REACHTOUCH" if arm_weight is None else "REACHTOUCH[schema]"
    return StabilityResult(
        controller=f"{label}: {reach.name} ◁ {touch.name}", method="Linearize + sampled Lyapunov (phi_touch)",
        stable=verdict == "stable", verdict=verdict, margin=1.0 - rho if math.isfinite(rho) else None,
        region=f"{used} random arm+hand poses near the grip with all fingertips on the ball",
        eigenvalues=_eig_list(modes),
        details={"worst_relative_dphi": worst, "spectral_radius": rho, "forces_at_grip": magnitudes.tolist()})


def _first_contact(hand_plant, X_WP: np.ndarray) -> np.ndarray:
    """Hand posture (palm at X_WP = identity) where closing fingers first press on the ball.

    Touch is undefined ("-") until a fingertip is in contact, so the analysis
    starts where the hand, closed uniformly from open, first touches.
    """
    from dexter_drake.resources import HAND_COUPLERS as COUPLERS

    context = hand_plant.CreateDefaultContext()
    centre = np.asarray(BALL_IN_HAND)
    for closing in np.linspace(0.0, 1.5, 301):
        q = TOUCH_OPEN + np.array([0.0, closing, closing, closing])
        values = dict(zip(HAND_JOINTS, q))
        for name, value in values.items():
            hand_plant.GetJointByName(name).set_angle(context, value)
        for f, l, g, o in COUPLERS:
            hand_plant.GetJointByName(f).set_angle(context, g * values[l] + o)
        for i in (1, 2, 3):
            tip = hand_plant.GetFrameByName(f"finger{i}_tip").CalcPoseInWorld(context).multiply([0, 0, 0.006])
            if np.linalg.norm(tip - centre) < BALL_RADIUS + TIP_RADIUS - 0.001:
                return q
    raise RuntimeError("the closing fingers never meet the analysis ball")


def _fk_pose_frame(plant, frame: str, q_arm):
    context = plant.CreateDefaultContext()
    inst = plant.GetModelInstanceByName("right_arm")
    for name, value in zip(ARM_JOINTS, q_arm):
        plant.GetJointByName(name, inst).set_angle(context, value)
    return plant.GetFrameByName(frame, plant.GetModelInstanceByName("right_hand")).CalcPoseInWorld(context)


def _fk_pose(plant, q_arm):
    context = plant.CreateDefaultContext()
    inst = plant.GetModelInstanceByName("right_arm")
    for name, value in zip(ARM_JOINTS, q_arm):
        plant.GetJointByName(name, inst).set_angle(context, value)
    return plant.GetFrameByName("palm", plant.GetModelInstanceByName("right_hand")).CalcPoseInWorld(context)


@dataclasses.dataclass
class _CompositeHandle:
    q_sink: object  # a system whose input port 0 takes the full q
    superior: object  # the superior controller (its phi is the Lyapunov candidate)
    composite: object
    contact: object = None


def _open_loop_composite(build: Callable):
    """q -> (defined_sup, phi_sup, composite delta) for sampled checks of a composite."""
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    h = build(builder)
    builder.ExportInput(h.q_sink.get_input_port(0), "q")
    builder.ExportOutput(h.superior.GetOutputPort("defined"), "defined")
    builder.ExportOutput(h.superior.GetOutputPort("phi"), "phi")
    builder.ExportOutput(h.composite.get_output_port(), "delta_tau")
    return _evaluator(builder, [h.contact] if h.contact is not None else [])


def _Fanout(n: int):
    """The entry point of q: a PassThrough (scalar-convertible), fanned out by its one output port."""
    from pydrake.systems.primitives import PassThrough

    return PassThrough(n)


# ----------------------------------------------------------------------------------------------
# The report.
# ----------------------------------------------------------------------------------------------

def analyse_schema_reachtouch(samples: int = DEFAULT_SAMPLES // 4, seed: int = 0) -> StabilityResult:
    """The schema's REACHTOUCH: its ratio, and its touch on hand and arm (diagrams.schema)."""
    from dexter_drake.diagrams import schema

    return analyse_reachtouch(samples, seed, ratio=schema.REACH_TOUCH_RATIO,
                              arm_weight=schema.TOUCH_ARM_WEIGHT if schema.TOUCH_MOVES_ARM else None)


ANALYSES = {
    "saccade": analyse_saccade,
    "track": analyse_track,
    "reach": analyse_reach,
    "touch": analyse_touch,
    "SEARCHTRACK": analyse_searchtrack,
    "REACHTOUCH": analyse_reachtouch,
    "REACHTOUCH[schema]": analyse_schema_reachtouch,
}


def report(only: Sequence[str] | None = None, samples: int | None = None) -> list[StabilityResult]:
    """Runs the analyses (all, or those named in `only`) with the shipped gains."""
    out = []
    for key, fn in ANALYSES.items():
        if only and key not in only:
            continue
        out.append(fn() if samples is None else fn(samples=samples))
    return out


def format_table(results: Sequence[StabilityResult]) -> str:
    """The report as an aligned text table."""
    headers = ["controller", "method", "result", "margin", "region"]
    rows = [[r.controller, r.method, r.verdict, "n/a" if r.margin is None else f"{r.margin:.3f}", r.region]
            for r in results]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in rows]
    return "\n".join(lines)
