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

CONTROL_PERIOD = 0.04  # s
MOTOR_TIME_CONSTANT = 0.02  # s: lumped lag of the 1 kHz PD motor units
DEFAULT_SAMPLES = 400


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
    margin: float
    region: str
    eigenvalues: list[list[float]]
    details: dict

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


# ----------------------------------------------------------------------------------------------
# Shared pieces.
# ----------------------------------------------------------------------------------------------

def _verdict(rho: float, lyapunov_ok: bool) -> str:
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


def _linearise(diagram, context, output_port_index: int, rows: slice | None = None):
    from pydrake.systems.framework import InputPortSelection, OutputPortIndex
    from pydrake.systems.primitives import Linearize

    lin = Linearize(diagram, context, input_port_index=InputPortSelection.kNoInput,
                    output_port_index=OutputPortIndex(output_port_index), equilibrium_check_tolerance=1e-5)
    A, C = lin.A(), lin.C()
    if rows is not None:
        C = C[rows]
    modes = task_modes(A, C)
    return A, modes


def _eig_list(modes: np.ndarray) -> list[list[float]]:
    order = np.argsort(-np.abs(modes))
    return [[float(np.real(m)), float(np.imag(m))] for m in modes[order]]


def _plant(models: Sequence[tuple[str, str, str | None]], welds: Callable):
    """A kinematic MultibodyPlant of Dexter parts: (sdf file, instance name, poses)."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    from dexter_drake.dexter_model import sdf_text

    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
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
    kin, ctrl = build(builder)
    builder.ExportInput(kin.get_input_port(), "q")
    for port in ("delta_tau", "phi", "defined"):
        builder.ExportOutput(ctrl.GetOutputPort(port), port)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    ports = [diagram.GetOutputPort(p) for p in ("defined", "phi", "delta_tau")]

    def evaluate(q):
        diagram.get_input_port(0).FixValue(context, q)
        return (ports[0].Eval(context)[0] > 0.5, float(ports[1].Eval(context)[0]), np.array(ports[2].Eval(context)))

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
    from dexter_drake.systems.controllers import Gains, SaccadeLaw

    kw = {} if gains is None else {"gains": gains}
    return SaccadeLaw(len(HEAD_JOINTS), retarget=False, target=target, **kw)


def sos_descent(law, target: np.ndarray, eps: float = 1e-6) -> tuple[bool, str]:
    """SOS proof that phi decreases along the saccade's (unsaturated) reduced loop.

    Builds phi(q + delta(q)) - phi(q) symbolically from the law itself and asks
    a conic solver for a Gram matrix certifying -(that) - eps |e|^2 is SOS.
    Returns (proved, solver name).
    """
    from pydrake.solvers import ClarabelSolver, CsdpSolver, MathematicalProgram, ScsSolver

    prog = MathematicalProgram()
    e = prog.NewIndeterminates(len(target), "e")
    q = target + e
    defined, phi, grad, J = law.evaluate({"sigma": q}, np.zeros(0))
    g = law.gains
    delta = control_basis.controller_increment(J, grad, g.gain, g.damping, None)
    phi_next = potentials.saccade_potential(q + delta, target)[0]
    prog.AddSosConstraint((-(phi_next - phi) - eps * e.dot(e)).Expand())
    for solver in (ClarabelSolver(), ScsSolver(), CsdpSolver()):
        if solver.available() and solver.enabled():
            result = solver.Solve(prog)
            return bool(result.is_success()), solver.solver_id().name()
    return False, "none"


def analyse_saccade(gains=None) -> StabilityResult:
    """saccade(sigma=head_joints, tau=head): Linearize + explicit SOS."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dexter_drake.systems.controllers import Controller, MotorUnitModel

    target = np.array([0.3, -0.4])
    law = saccade_law(gains, target)
    builder = DiagramBuilder()
    ctrl = builder.AddSystem(Controller(law, CONTROL_PERIOD))
    motor = builder.AddSystem(MotorUnitModel(law.n, CONTROL_PERIOD, MOTOR_TIME_CONSTANT))
    builder.Connect(builder.AddSystem(ConstantVectorSource([1.0])).get_output_port(), ctrl.GetInputPort("enable"))
    builder.Connect(motor.GetOutputPort("position_measured"), ctrl.GetInputPort("sigma"))
    builder.Connect(ctrl.GetOutputPort("delta_tau"), motor.GetInputPort("delta_tau"))
    builder.ExportOutput(motor.GetOutputPort("position_measured"), "q")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    motor.set_positions(motor.GetMyMutableContextFromRoot(context), target)
    _, modes = _linearise(diagram, context, 0)
    rho = float(np.max(np.abs(modes)))
    proved, solver = sos_descent(law, target)
    step = law.gains.max_step / (law.gains.gain / (1.0 + law.gains.damping ** 2))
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
    from dexter_drake.dexter_model import camera_pose_on_tilt

    layout = Layout()
    poses = {"tilt_link": " ".join(map(str, (0.0, 0.0, layout.tilt_above_pan, 0.0, 0.0, 0.0)))}
    for side in ("left", "right"):
        xyz, rpy = camera_pose_on_tilt(layout, side)
        poses[f"{side}_camera"] = " ".join(map(str, (*xyz, *rpy)))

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


def _centred_target(plant, q: np.ndarray, depth: float) -> np.ndarray:
    """A point `depth` m ahead of the camera pair's midpoint at head pose q."""
    context = plant.CreateDefaultContext()
    for name, value in zip(HEAD_JOINTS, q):
        plant.GetJointByName(name).set_angle(context, value)
    XL = plant.GetFrameByName("left_camera").CalcPoseInWorld(context)
    XR = plant.GetFrameByName("right_camera").CalcPoseInWorld(context)
    mid = 0.5 * (XL.translation() + XR.translation())
    return mid + depth * XL.rotation().matrix()[:, 2]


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

    from dexter_drake.systems.controllers import Controller, MotorUnitModel
    from dexter_drake.systems.perception import TargetProjection

    plant = _head_plant()
    law = track_law(gains)
    q_a = np.array([0.2, -0.5])
    target = _centred_target(plant, q_a, 1.0)

    def build(builder, target, closed: bool):
        kin = builder.AddSystem(_head_kinematics(plant))
        ctrl = builder.AddSystem(Controller(law, CONTROL_PERIOD))
        proj = builder.AddSystem(TargetProjection(camera_model(), target))
        builder.Connect(builder.AddSystem(ConstantVectorSource([1.0])).get_output_port(), ctrl.GetInputPort("enable"))
        _wire_track(builder, kin, ctrl, proj)
        return kin, ctrl, proj

    builder = DiagramBuilder()
    kin, ctrl, proj = build(builder, target, True)
    motor = builder.AddSystem(MotorUnitModel(law.n, CONTROL_PERIOD, MOTOR_TIME_CONSTANT))
    builder.Connect(motor.GetOutputPort("position_measured"), kin.get_input_port())
    builder.Connect(ctrl.GetOutputPort("delta_tau"), motor.GetInputPort("delta_tau"))
    builder.ExportOutput(proj.GetOutputPort("left_blob"), "left_blob")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    motor.set_positions(motor.GetMyMutableContextFromRoot(context), q_a)
    _, modes = _linearise(diagram, context, 0, slice(perception.BLOB_U, perception.BLOB_V + 1))
    rho = float(np.max(np.abs(modes)))

    def build_open(b, tgt):
        kin, ctrl, _ = build(b, tgt, False)
        return kin, ctrl

    ok, worst, used = _sampled(build_open, _head_samples(plant, samples, seed), 1e-3)
    verdict = _verdict(rho, ok)
    return StabilityResult(
        controller=law.name, method="Linearize + sampled Lyapunov", stable=verdict == "stable", verdict=verdict,
        margin=1.0 - rho,
        region=f"{used} random (head pose, target) pairs: pan/tilt within limits, target 0.5-1.6 m, in both images",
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


def reach_law(gains=None):
    from dexter_drake.systems.controllers import ReachLaw

    kw = {} if gains is None else {"gains": gains}
    return ReachLaw(len(ARM_JOINTS), **kw)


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
        q_target = rng.uniform(lo + 0.05, hi - 0.05)  # the target: a reachable point
        out.append((q, _fk(plant, "palm_face", "right_hand", ARM_JOINTS, q_target)))
    return out


def analyse_reach(gains=None, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> StabilityResult:
    """reach(sigma=stereo, tau=right_arm): Linearize + sampled Lyapunov over the workspace."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dexter_drake.systems.controllers import Controller, MotorUnitModel

    plant = _arm_hand_plant()
    law = reach_law(gains)
    target = _fk(plant, "palm_face", "right_hand", ARM_JOINTS, REACH_POSTURE)

    def build(builder, target):
        kin = builder.AddSystem(_arm_kinematics(plant))
        ctrl = builder.AddSystem(Controller(law, CONTROL_PERIOD))
        builder.Connect(builder.AddSystem(ConstantVectorSource([1.0])).get_output_port(), ctrl.GetInputPort("enable"))
        builder.Connect(_stereo_source(builder, target).get_output_port(), ctrl.GetInputPort("sigma"))
        builder.Connect(kin.GetOutputPort("hand_pose"), ctrl.GetInputPort("hand_pose"))
        builder.Connect(kin.GetOutputPort("hand_jacobian"), ctrl.GetInputPort("hand_jacobian"))
        return kin, ctrl

    builder = DiagramBuilder()
    kin, ctrl = build(builder, target)
    motor = builder.AddSystem(MotorUnitModel(law.n, CONTROL_PERIOD, MOTOR_TIME_CONSTANT))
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
        region=f"{used} random (arm pose, reachable target) pairs over the joint limits",
        eigenvalues=_eig_list(modes), details={"worst_relative_dphi": worst, "spectral_radius": rho})
