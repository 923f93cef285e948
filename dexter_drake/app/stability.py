"""Stability of the control basis as it runs: every controller and composite of a scenario.

The loops are built by diagrams/stability_loops.py with the control layers' own
builders (`add_head_layer`, `add_limb_layer`) from the scenario's `control:`
block, the same builders and block the schema station and the exploration
diagram use; this module analyses them and reports, per loop, the period and
gains it read back from the built loop beside the verdict.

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
   workspace, with the motor units ideal (q = q_ref).

Verdict: "unstable" if a task mode lies outside the unit circle, "stable" if
all lie inside and the Lyapunov check passes, "not proven" otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import InputPortSelection, OutputPortIndex
from pydrake.systems.primitives import Linearize
from pydrake.solvers import ClarabelSolver, CsdpSolver, MathematicalProgram, ScsSolver

from dexter_drake import control_basis, perception, potentials
from dexter_drake.control_config import ControlConfig, Gains
from dexter_drake.diagrams import stability_loops as L
from dexter_drake.diagrams.control import HAND_PRESHAPE
from dexter_drake.qlearning import rng_stream
from dexter_drake.resources import ARM_JOINTS, HAND_JOINTS, HEAD_JOINTS
from dexter_drake.scenario import Scenario, resolve_scenario

DEFAULT_SAMPLES = 400
#: The scenario analysed when none is given.
DEFAULT_SCENARIO = "station"


@dataclasses.dataclass
class StabilityResult:
    """One row of the stability report.

    Attributes:
        name: the loop's key ("saccade", "track", ..., "REACHTOUCH").
        controller: the controller's or composite's name.
        period_s, offset_s: the loop's control period and offset, s, read from the built loop.
        gains: per controller of the loop, its gains as built; composites also
            their `composition_ratio` (and the head's `nullspace_damping`).
        method: how stability was established.
        stable: True only when the verdict is "stable".
        verdict: "stable", "not proven" or "unstable".
        margin: 1 - spectral radius of the linearised task modes.
        region: where the Lyapunov condition was checked.
        eigenvalues: task-mode eigenvalues of the linearisation, [re, im].
        details: numbers behind the verdict.
    """

    name: str
    controller: str
    period_s: float
    offset_s: float
    gains: dict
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

def _scenario(scenario: Scenario | None) -> Scenario:
    return scenario if scenario is not None else resolve_scenario(DEFAULT_SCENARIO)


def _with_gains(control: ControlConfig, layer: str, **gains: Gains) -> ControlConfig:
    """`control` with some of a layer's controller gains replaced (None: kept)."""
    block = getattr(control, layer)
    block = dataclasses.replace(block, **{k: v for k, v in gains.items() if v is not None})
    return dataclasses.replace(control, **{layer: block})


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


def _linearise(diagram, context, output_port_index: int,
               output_map: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    lin = Linearize(diagram, context, input_port_index=InputPortSelection.kNoInput,
                    output_port_index=OutputPortIndex(output_port_index), equilibrium_check_tolerance=1e-5)
    C = lin.C() if output_map is None else output_map(lin.C())
    return task_modes(lin.A(), C)


def _eig_list(modes: np.ndarray) -> list[list[float]]:
    order = np.argsort(-np.abs(modes))
    return [[float(np.real(m)), float(np.imag(m))] for m in modes[order]]


def _timing(motor, controller) -> tuple[float, float]:
    """(period, offset) of a built loop, s: the period of its one periodic update (the
    motor-unit model's), the offset its controllers were built with."""
    event = motor.GetUniquePeriodicDiscreteUpdateAttribute()
    return float(event.period_sec()), float(controller.offset)


def _gains_of(controllers: dict, composite=None, nullspace: bool = False) -> dict:
    out = {c.controller_name: dataclasses.asdict(c.law.gains) for c in controllers.values()}
    if composite is not None:
        out["composition_ratio"] = composite.ratio
        if nullspace:
            out["nullspace_damping"] = composite.nullspace_damping
    return out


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


def _evaluator(diagram, contact_threshold: float | None = None):
    """q -> (defined, phi, delta_tau) of an open loop (diagrams.stability_loops, closed=False)."""
    context = diagram.CreateDefaultContext()
    ports = [diagram.GetOutputPort(p) for p in ("defined", "phi", "delta_tau")]

    def evaluate(q):
        diagram.get_input_port(0).FixValue(context, q)
        return (ports[0].Eval(context)[0] > 0.5, float(ports[1].Eval(context)[0]), np.array(ports[2].Eval(context)))

    def all_in_contact(q) -> bool:
        diagram.get_input_port(0).FixValue(context, q)
        f = np.asarray(diagram.GetOutputPort("forces").Eval(context)).reshape(-1, 3)
        return bool(np.all(np.linalg.norm(f, axis=1) > contact_threshold))

    evaluate.all_in_contact = all_in_contact
    return evaluate


def _sampled(open_loop: Callable, pairs, phi_floor: float):
    """Runs `_reduced_descent` over (q, target) pairs, one open loop per target."""
    worst, used = -math.inf, 0
    for q, target in pairs:
        _, worst_k, used_k = _reduced_descent(_evaluator(open_loop(target)), [q], phi_floor)
        if used_k:
            used += used_k
            worst = max(worst, worst_k)
    return used > 0 and worst < 0.0, worst, used


def _settle(diagram, context, seconds: float):
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    simulator.AdvanceTo(context.get_time() + seconds)


# ----------------------------------------------------------------------------------------------
# The head: saccade (polynomial, so an explicit SOS program), track, SEARCHTRACK.
# ----------------------------------------------------------------------------------------------

#: The saccade's analysed target (pan, tilt; rad), alone and below track.
SACCADE_TARGET = (0.3, -0.4)
SEARCH_SACCADE_TARGET = (-0.5, -0.2)
# The head's attractor for the track analyses: pan, tilt and a symmetric vergence
# whose optical axes meet 0.8 m ahead (the target is put there: centred in both images).
HEAD_ATTRACTOR = np.array([0.2, -0.5, math.atan(0.11 / 0.8), math.atan(0.11 / 0.8)])


def sos_descent(law, target: np.ndarray, eps: float = 1e-6) -> tuple[bool, str]:
    """SOS proof that phi decreases along the saccade's (unsaturated) reduced loop.

    Builds phi(q + delta(q)) - phi(q) symbolically from the law itself and asks
    a conic solver for a Gram matrix certifying -(that) - eps |e|^2 is SOS.
    Returns (proved, solver name).
    """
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


def _centred_target(plant, camera, q: np.ndarray) -> np.ndarray:
    """The fixation point at head pose q: where the two optical axes meet (midpoint of
    their closest approach), so a target there is centred in both images."""
    context = plant.CreateDefaultContext()
    for name, value in zip(HEAD_JOINTS, q):
        plant.GetJointByName(name).set_angle(context, value)
    X = [plant.GetFrameByName(f"{s}_camera").CalcPoseInWorld(context).GetAsMatrix4() for s in ("left", "right")]
    c = camera.principal_point
    p, gap = perception.triangulate(c, c, X[0], X[1], camera)
    if not (np.all(np.isfinite(p)) and gap < 1e-6):
        raise ValueError(f"the optical axes do not meet at head pose {q}")
    return p


def _head_samples(plant, camera, count: int, seed: int):
    """Random (q, target) pairs with the target visible in both cameras."""
    rng = rng_stream(seed, 3)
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
        uv = rng.uniform([20, 20], [camera.width - 20, camera.height - 20])
        target = XL.multiply(camera.ray(uv) * depth)
        XR = plant.GetFrameByName("right_camera").CalcPoseInWorld(context)
        p_R = XR.inverse().multiply(target)
        uv_R = camera.project(p_R)
        if p_R[2] > 0.1 and 0 <= uv_R[0] < camera.width and 0 <= uv_R[1] < camera.height:
            out.append((q, target))
    return out


def _head_setup(scenario, **gains):
    sc = _scenario(scenario)
    head = _with_gains(sc.control, "head", **gains).head
    plant = L.head_plant(sc.layout)
    camera = L.camera_model(sc)
    return head, plant, camera


def _head_modes(loop, q_a) -> np.ndarray:
    """Task modes of a closed head loop at q_a (rad): those both images' centroids observe."""
    context = loop.diagram.CreateDefaultContext()
    loop.motor.set_positions(loop.motor.GetMyMutableContextFromRoot(context), q_a)
    uv = [perception.BLOB_U, perception.BLOB_V]
    rows = uv + [perception.BLOB_SIZE + k for k in uv]
    return _linearise(loop.diagram, context, 0, output_map=lambda C: C[rows])


def head_saccade_law(scenario: Scenario | None = None, gains: Gains | None = None):
    """The saccade law as the head layer builds it from the scenario (fixed analysis target)."""
    head, plant, camera = _head_setup(scenario, saccade=gains)
    return L.head_loop(head, plant, camera, _centred_target(plant, camera, HEAD_ATTRACTOR), enabled=("saccade",),
                       saccade_target=SACCADE_TARGET).head.saccade.law


def analyse_saccade(scenario: Scenario | None = None, gains: Gains | None = None,
                    samples: int | None = None) -> StabilityResult:
    """saccade(sigma=head_joints, tau=head): Linearize + explicit SOS (`samples` is unused)."""
    head, plant, camera = _head_setup(scenario, saccade=gains)
    loop = L.head_loop(head, plant, camera, _centred_target(plant, camera, HEAD_ATTRACTOR), enabled=("saccade",),
                       saccade_target=SACCADE_TARGET)
    law = loop.head.saccade.law
    attractor = np.concatenate([SACCADE_TARGET, law.vergence_target])
    context = loop.diagram.CreateDefaultContext()
    loop.motor.set_positions(loop.motor.GetMyMutableContextFromRoot(context), attractor)
    modes = _linearise(loop.diagram, context, loop.diagram.GetOutputPort("q").get_index())
    rho = float(np.max(np.abs(modes)))
    proved, solver = sos_descent(law, attractor)
    g = law.gains
    step = math.inf if g.max_step is None else g.max_step / (g.gain / (1.0 + g.damping ** 2))
    period, offset = _timing(loop.motor, loop.head.saccade)
    return StabilityResult(
        name="saccade", controller=law.name, period_s=period, offset_s=offset,
        gains=_gains_of({"saccade": loop.head.saccade}),
        method=f"Linearize + SOS ({solver})", stable=_verdict(rho, proved) == "stable",
        verdict=_verdict(rho, proved), margin=1.0 - rho,
        region=f"global in the unsaturated zone |q - q*|_inf <= {step:.3g} rad; saturation only shortens steps",
        eigenvalues=_eig_list(modes), details={"sos_proved": proved, "spectral_radius": rho})



def _lyapunov_result(name: str, motor, controller, modes, rho: float, ok: bool, worst: float,
                     region: str) -> StabilityResult:
    """The report row of a loop certified by Linearize + sampled Lyapunov decrease."""
    verdict = _verdict(rho, ok)
    period, offset = _timing(motor, controller)
    return StabilityResult(
        name=name, controller=controller.controller_name, period_s=period, offset_s=offset,
        gains=_gains_of({name: controller}), method="Linearize + sampled Lyapunov", stable=verdict == "stable",
        verdict=verdict, margin=1.0 - rho, region=region,
        eigenvalues=_eig_list(modes), details={"worst_relative_dphi": worst, "spectral_radius": rho})

def analyse_track(scenario: Scenario | None = None, gains: Gains | None = None,
                  samples: int = DEFAULT_SAMPLES, seed: int = 0) -> StabilityResult:
    """track(sigma=left_image+right_image, tau=head): Linearize + sampled Lyapunov."""
    head, plant, camera = _head_setup(scenario, track=gains)
    loop = L.head_loop(head, plant, camera, _centred_target(plant, camera, HEAD_ATTRACTOR), enabled=("track",))
    modes = _head_modes(loop, HEAD_ATTRACTOR)
    rho = float(np.max(np.abs(modes)))
    ok, worst, used = _sampled(lambda t: L.head_loop(head, plant, camera, t, enabled=("track",), closed=False).diagram,
                               _head_samples(plant, camera, samples, seed), 1e-3)
    return _lyapunov_result("track", loop.motor, loop.head.tracks["track"], modes, rho, ok, worst,
                            f"{used} random (head pose, target) pairs: pan, tilt and both vergences within "
                            f"limits, target 0.5-1.6 m, in both images")


def analyse_searchtrack(scenario: Scenario | None = None, samples: int = DEFAULT_SAMPLES // 4,
                        seed: int = 0) -> StabilityResult:
    """SEARCHTRACK = saccade ◁ track on the head: Linearize + sampled descent of phi_track."""
    head, plant, camera = _head_setup(scenario)
    loop = L.head_loop(head, plant, camera, _centred_target(plant, camera, HEAD_ATTRACTOR),
                       saccade_target=SEARCH_SACCADE_TARGET)
    # Fixating configurations form a curve (pan and the eyes' conjugate turn are
    # redundant): motion along it leaves both images unchanged, a self-motion.
    modes = _head_modes(loop, HEAD_ATTRACTOR)
    rho = float(np.max(np.abs(modes)))
    ok, worst, used = _sampled(lambda t: L.head_loop(head, plant, camera, t, saccade_target=SEARCH_SACCADE_TARGET,
                                                     closed=False).diagram,
                               _head_samples(plant, camera, samples, seed), 1e-3)
    verdict = _verdict(rho, ok)
    h = loop.head
    period, offset = _timing(loop.motor, h.saccade)
    return StabilityResult(
        name="SEARCHTRACK",
        controller=f"SEARCHTRACK: {h.saccade.controller_name} ◁ {h.tracks['track'].controller_name}",
        period_s=period, offset_s=offset, gains=_gains_of(h.controllers, h.composite, nullspace=True),
        method="Linearize + sampled Lyapunov (phi_track)", stable=verdict == "stable", verdict=verdict,
        margin=1.0 - rho, region=f"{used} random (head pose, target) pairs, target in both images",
        eigenvalues=_eig_list(modes), details={"worst_relative_dphi": worst, "spectral_radius": rho})


# ----------------------------------------------------------------------------------------------
# The limb: reach, touch, REACHTOUCH on the right WAM and BarrettHand.
# ----------------------------------------------------------------------------------------------

REACH_POSTURE = np.array([0.3, 0.6, 0.0, 1.6, 0.0, 0.4, 0.0])
BALL_IN_HAND = (0.0, 0.0, 0.13)  # m, in the palm frame (a 4 cm ball resting near the palm face)
FAR_AWAY = (10.0, 10.0, 10.0)  # m: a ball no fingertip touches


def _limb_setup(scenario, **gains):
    sc = _scenario(scenario)
    return _with_gains(sc.control, "arm", **gains).arm, L.arm_hand_plant()


def _grasp_world(plant, q_arm, q_hand=HAND_PRESHAPE) -> np.ndarray:
    """The grasp point (m, world) at arm posture q_arm."""
    context = plant.CreateDefaultContext()
    L.set_arm(plant, context, q_arm)
    L.set_hand(plant, context, q_hand)
    X = plant.GetFrameByName("palm_face", plant.GetModelInstanceByName("right_hand")).CalcPoseInWorld(context)
    return np.asarray(X.multiply(L.grasp_point(plant)))


def _ball_in_hand(plant, q_arm) -> np.ndarray:
    """The analysis ball's centre (m, world) with the arm at q_arm: `BALL_IN_HAND` in the palm frame."""
    context = plant.CreateDefaultContext()
    L.set_arm(plant, context, q_arm)
    X = plant.GetFrameByName("palm", plant.GetModelInstanceByName("right_hand")).CalcPoseInWorld(context)
    return np.asarray(X.multiply(np.asarray(BALL_IN_HAND)))


def _first_contact(plant, q_arm, ball) -> np.ndarray:
    """Hand posture where each finger, closed from open on its own, first presses on the ball.

    Touch is undefined ("-") until a fingertip is in contact, so the analysis
    starts where the closing fingers touch. Each finger stops at its own first
    contact (a guarded move that stops on contact, as the station's rigid ball
    stops it): a finger closed on towards the ball at the guarded move's speed
    would carry the motor units' reference lag (about 0.2 s of motion) into this
    model's soft ball and, with its ideal servos, pass through it. The settled
    grip, the attractor analysed, is the same (docs/control_basis.md).
    """
    context = plant.CreateDefaultContext()
    L.set_arm(plant, context, q_arm)
    inst = plant.GetModelInstanceByName("right_hand")
    q = np.zeros(4)
    for i in (1, 2, 3):
        for closing in np.linspace(0.0, 1.5, 301):
            q[i] = closing
            L.set_hand(plant, context, q)
            tip = plant.GetFrameByName(f"finger{i}_tip", inst).CalcPoseInWorld(context).multiply([0, 0, 0.006])
            if np.linalg.norm(tip - ball) < L.BALL_RADIUS + L.TIP_RADIUS - 0.001:
                break
        else:
            raise RuntimeError(f"closing finger {i} never meets the analysis ball")
    return q


def _arm_samples(plant, count: int, seed: int):
    rng = rng_stream(seed, 4)
    inst = plant.GetModelInstanceByName("right_arm")
    lo = np.array([plant.GetJointByName(j, inst).position_lower_limits()[0] for j in ARM_JOINTS])
    hi = np.array([plant.GetJointByName(j, inst).position_upper_limits()[0] for j in ARM_JOINTS])
    out = []
    for _ in range(count):
        q = rng.uniform(lo + 0.05, hi - 0.05)
        q_target = rng.uniform(lo + 0.05, hi - 0.05)  # the target: a reachable grasp point
        out.append((np.concatenate([q, HAND_PRESHAPE]), _grasp_world(plant, q_target)))
    return out


def _magnitude_rows(forces: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Maps the Jacobian of the 9 force components to that of the 3 magnitudes (the task)."""
    normals = forces.reshape(3, 3) / np.linalg.norm(forces.reshape(3, 3), axis=1, keepdims=True)
    return lambda C: np.vstack([normals[i] @ C[3 * i:3 * i + 3] for i in range(3)])


def analyse_reach(scenario: Scenario | None = None, gains: Gains | None = None,
                  samples: int = DEFAULT_SAMPLES, seed: int = 0) -> StabilityResult:
    """reach(sigma=stereo, tau=right_arm): Linearize + sampled Lyapunov over the workspace."""
    arm, plant = _limb_setup(scenario, reach=gains)
    target = _grasp_world(plant, REACH_POSTURE)
    loop = L.limb_loop(arm, plant, target, FAR_AWAY, enabled=("reach",))
    context = loop.diagram.CreateDefaultContext()
    loop.motor.set_positions(loop.motor.GetMyMutableContextFromRoot(context),
                             np.concatenate([REACH_POSTURE, HAND_PRESHAPE]))
    modes = _linearise(loop.diagram, context, loop.diagram.GetOutputPort("grasp_pose").get_index(),
                       output_map=lambda C: C[:3])
    rho = float(np.max(np.abs(modes)))
    ok, worst, used = _sampled(lambda t: L.limb_loop(arm, plant, t, FAR_AWAY, enabled=("reach",), closed=False).diagram,
                               _arm_samples(plant, samples, seed), 1e-8)
    return _lyapunov_result("reach", loop.motor, loop.limb.reaches["reach"], modes, rho, ok, worst,
                            f"{used} random (arm pose, reachable grasp point) pairs over the joint limits")


def _analyse_grip(scenario, enabled: Sequence[str], name: str, samples: int, seed: int,
                  gains: Gains | None = None) -> StabilityResult:
    """touch alone, or REACHTOUCH = reach ◁ touch: Linearize at the grip + sampled descent of phi_touch."""
    arm, plant = _limb_setup(scenario, touch=gains)
    ball = _ball_in_hand(plant, REACH_POSTURE)
    # At the grip REACHTOUCH's reach is at rest too: its target is the grasp point there.
    target = _grasp_world(plant, REACH_POSTURE)
    loop = L.limb_loop(arm, plant, target, ball, enabled=enabled)
    context = loop.diagram.CreateDefaultContext()
    motor_ctx = loop.motor.GetMyMutableContextFromRoot(context)
    loop.motor.set_positions(motor_ctx, np.concatenate([REACH_POSTURE, _first_contact(plant, REACH_POSTURE, ball)]))
    # The attractor is where the closing fingers settle on the ball: found by running the loop.
    _settle(loop.diagram, context, 12.0)
    q_star = np.array(loop.motor.GetOutputPort("position_measured").Eval(motor_ctx))
    loop.motor.set_positions(motor_ctx, q_star)
    forces_port = loop.diagram.GetOutputPort("forces")
    forces = np.array(forces_port.Eval(context))
    magnitudes = np.linalg.norm(forces.reshape(3, 3), axis=1)
    touch = loop.limb.touch
    if np.all(np.abs(magnitudes - touch.law.params.reference_force) < 0.05):
        modes = _linearise(loop.diagram, context, forces_port.get_index(), output_map=_magnitude_rows(forces))
        rho = float(np.max(np.abs(modes)))
    else:
        modes, rho = np.array([]), math.nan
    evaluate = _evaluator(L.limb_loop(arm, plant, target, ball, enabled=enabled, closed=False).diagram,
                          touch.law.params.contact_threshold)
    rng = rng_stream(seed, 6)
    pairs, tries = [], 0
    arm_spread = 0.02 if touch.law.n > len(HAND_JOINTS) or "reach" in enabled else 0.0
    while len(pairs) < samples and tries < 50 * samples:
        tries += 1
        q = q_star + np.concatenate([rng.uniform(-arm_spread, arm_spread, size=len(ARM_JOINTS)),
                                     rng.uniform(-0.15, 0.15, size=len(HAND_JOINTS))])
        if evaluate.all_in_contact(q):
            pairs.append(q)
    ok, worst, used = _reduced_descent(evaluate, pairs, 1e-4)
    verdict = _verdict(rho, ok)
    period, offset = _timing(loop.motor, touch)
    limb = loop.limb
    if "reach" in enabled:
        controller = f"{name}: {limb.reaches['reach'].controller_name} ◁ {touch.controller_name}"
        gains_out = _gains_of(limb.controllers, limb.composite)
    else:
        controller, gains_out = touch.controller_name, _gains_of({"touch": touch})
    return StabilityResult(
        name=name, controller=controller, period_s=period, offset_s=offset, gains=gains_out,
        method="Linearize + sampled Lyapunov (phi_touch)", stable=verdict == "stable", verdict=verdict,
        margin=1.0 - rho if math.isfinite(rho) else None,
        region=(f"{used} random arm+hand poses near the grip with all fingertips on a "
                f"{L.BALL_RADIUS * 100:.0f} cm compliant ball (k = {arm.contact_stiffness:.0f} N/m)"),
        eigenvalues=_eig_list(modes),
        details={"worst_relative_dphi": worst, "spectral_radius": rho, "grip": q_star.tolist(),
                 "forces_at_grip": magnitudes.tolist()})


def analyse_touch(scenario: Scenario | None = None, gains: Gains | None = None,
                  samples: int = DEFAULT_SAMPLES, seed: int = 0) -> StabilityResult:
    """touch(sigma=fingertips, tau=right_hand[+right_arm]): Linearize at the grip + sampled Lyapunov."""
    return _analyse_grip(scenario, ("touch",), "touch", samples, seed, gains)


def analyse_reachtouch(scenario: Scenario | None = None, samples: int = DEFAULT_SAMPLES // 4,
                       seed: int = 0) -> StabilityResult:
    """REACHTOUCH = reach ◁ touch on arm + hand, as the schema runs it."""
    return _analyse_grip(scenario, ("reach", "touch"), "REACHTOUCH", samples, seed)


# ----------------------------------------------------------------------------------------------
# The report.
# ----------------------------------------------------------------------------------------------

ANALYSES = {
    "saccade": analyse_saccade,
    "track": analyse_track,
    "reach": analyse_reach,
    "touch": analyse_touch,
    "SEARCHTRACK": analyse_searchtrack,
    "REACHTOUCH": analyse_reachtouch,
}


def report(only: Sequence[str] | None = None, samples: int | None = None,
           scenario: Scenario | None = None) -> list[StabilityResult]:
    """Runs the analyses (all, or those named in `only`) on the scenario's control block."""
    sc = _scenario(scenario)
    out = []
    for key, fn in ANALYSES.items():
        if only and key not in only:
            continue
        out.append(fn(sc) if samples is None else fn(sc, samples=samples))
    return out


def format_table(results: Sequence[StabilityResult]) -> str:
    """The report as an aligned text table."""
    headers = ["loop", "period", "result", "margin", "controller", "method", "region"]
    rows = [[r.name, f"{r.period_s:g} s" + (f" +{r.offset_s * 1e3:g} ms" if r.offset_s else ""), r.verdict,
             "n/a" if r.margin is None else f"{r.margin:.3f}", r.controller, r.method, r.region]
            for r in results]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in rows]
    return "\n".join(lines)
