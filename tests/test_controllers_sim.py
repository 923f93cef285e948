"""The control basis on the simulated robot: each primitive from 10 random starts.

Physics tests (marked `physics`) run the station with the control layer
(diagrams.control). Each start puts the robot somewhere random, enables one
controller and checks its predicate goes X -> 0 -> 1 and the controller did
its job (track: ball centred in both images; reach: the grasp point on the triangulated target; touch:
fingertips pressing). Composition is checked on the analysis loops (fast).
"""

import math

import numpy as np
import pytest

from dexter_drake import perception as P
from dexter_drake.predicate import Predicate

SCENARIO = """
name: control_test
cameras: {sample_depth: false}
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: red_ball, colour: red, shape: ball, position: [0.80, 0.0, 0.79], size: [0.04]}
"""
STARTS = 10
BALL_RADIUS = 0.04
TABLE_TOP = 0.75
REACH_OFFSET = (0.0, -0.12, 0.05)  # grasp point beside the ball, not between it and the cameras
CAMERA = P.CameraModel(320, 240, 0.9)


@pytest.fixture(scope="module")
def rig():
    from pydrake.systems.analysis import Simulator

    from dexter_drake.diagrams.control import make_controlled_station
    from dexter_drake.scenario import loads_scenario

    cs = make_controlled_station(loads_scenario(SCENARIO), colours=["red"], reach_target_offset=REACH_OFFSET)
    simulator = Simulator(cs.diagram)
    context = simulator.get_mutable_context()
    cs.initialize_inputs(context)
    return cs, simulator, context


def _start(rig, *, ball=None, head=None, arm=None, hand=None):
    cs, simulator, context = rig
    context.SetTime(0.0)
    res = cs.station.info.resources
    cs.station.set_object_position(context, "red_ball", ball if ball is not None else [0.9, 0.45, 0.79])
    cs.set_positions(context, "head", head if head is not None else res["head"].home)
    cs.set_positions(context, "right_arm", arm if arm is not None else res["right_arm"].home)
    cs.set_positions(context, "right_hand", hand if hand is not None else res["right_hand"].home)
    for key in cs.keys:
        cs.enable(context, key, False)
    simulator.Initialize()


def _run(rig, key, *, also=(), settle=0.2, timeout=6.0):
    """Runs `key` (and `also`) until its predicate is 1; returns the predicate sequence."""
    cs, simulator, context = rig
    for k in also:
        cs.enable(context, k, True)
    simulator.AdvanceTo(context.get_time() + settle)
    seq = [cs.predicate(context, key)]
    cs.enable(context, key, True)
    end = context.get_time() + timeout
    while context.get_time() < end - 1e-9:
        simulator.AdvanceTo(context.get_time() + 0.1)
        seq.append(cs.predicate(context, key))
        if seq[-1] == Predicate.QUIESCENT:
            break
    return seq


def _collapse(seq):
    out = []
    for p in seq:
        if not out or out[-1] != p:
            out.append(p)
    return "".join(p.symbol for p in out)


def _out(cs, context, name):
    return np.asarray(cs.diagram.GetOutputPort(name).Eval(context))


def _ball_truth(cs, context):
    poses = _out(cs, context, "object_poses").reshape(-1, 7)
    return poses[cs.station.info.object_names.index("red_ball"), :3]


def _looking_at(point, rng, spread=0.2, vergence=None):
    """A head posture near the one that looks at `point`, within the joint limits.

    Vergence (left, right) as given, else neutral (resources.NEUTRAL_VERGENCE).
    """
    from dexter_drake.resources import NEUTRAL_VERGENCE

    pan = math.atan2(point[1], point[0]) + rng.uniform(-spread, spread)
    dz = 1.5 - point[2]
    tilt = -math.atan2(dz, math.hypot(point[0], point[1])) + rng.uniform(-spread, spread)
    v = (NEUTRAL_VERGENCE, NEUTRAL_VERGENCE) if vergence is None else vergence
    return np.array([pan, min(max(tilt, -0.76), 0.5), *v])


@pytest.mark.physics
@pytest.mark.render
def test_track_from_random_starts_centres_the_ball(rig):
    cs, simulator, context = rig
    rng = np.random.default_rng(10)
    centre = P.CameraModel(320, 240, 0.9).principal_point
    worst = np.zeros(4)  # |u_L - c_x|, |v_L - c_y|, |u_R - c_x|, |v_R - c_y|, px
    for start in range(STARTS):
        ball = np.array([rng.uniform(0.75, 0.9), rng.uniform(-0.3, 0.3), TABLE_TOP + BALL_RADIUS])
        # Random pan/tilt near the ball and random, independent vergence per camera (rad).
        head = _looking_at(ball, rng, vergence=rng.uniform(-0.1, 0.3, size=2))
        _start(rig, ball=ball, head=head)
        seq = _run(rig, "track.red")
        assert _collapse(seq) == "X01", (start, _collapse(seq))
        left, right = _out(cs, context, "perception.red.left_blob"), _out(cs, context, "perception.red.right_blob")
        assert left[P.BLOB_FOUND] == 1.0 and right[P.BLOB_FOUND] == 1.0
        # The BiSight verges: the ball is centred in BOTH images, each image's u and v.
        error = np.abs(np.concatenate([left[P.BLOB_U:P.BLOB_V + 1] - centre,
                                       right[P.BLOB_U:P.BLOB_V + 1] - centre]))
        assert np.all(error < 5.0), (start, error)
        worst = np.maximum(worst, error)
    print(f"track: worst |error| over {STARTS} starts (u_L, v_L, u_R, v_R) = {np.round(worst, 2)} px")


@pytest.mark.physics
@pytest.mark.render
def test_reach_from_random_starts_puts_the_grasp_point_on_the_target(rig):
    cs, simulator, context = rig
    rng = np.random.default_rng(11)
    res = cs.station.info.resources["right_arm"]
    grasp = cs.limb.arm_kinematics
    for start in range(STARTS):
        ball = np.array([rng.uniform(0.5, 0.75), rng.uniform(-0.3, 0.05), TABLE_TOP + BALL_RADIUS])
        arm = res.clip(res.home + rng.uniform(-0.3, 0.3, size=res.size))
        _start(rig, ball=ball, head=_looking_at(ball, rng, 0.1), arm=arm)
        # The layer's reach is the schema's gentle one (at most 0.02 rad per 40 ms period,
        # 0.5 rad/s: control.arm.reach), so a start up to 0.3 rad off home plus the way
        # to the ball takes longer than the head's track: 12 s of simulated time.
        seq = _run(rig, "reach.red", also=("track.red",), settle=0.3, timeout=12.0)
        assert _collapse(seq) == "X01", (start, _collapse(seq))
        stereo = _out(cs, context, "perception.red.stereo")
        assert stereo[P.STEREO_FOUND] == 1.0
        target = stereo[P.STEREO_X] + np.asarray(REACH_OFFSET)
        p = np.asarray(grasp.GetOutputPort("grasp_pose").Eval(grasp.GetMyContextFromRoot(context)))[:3]
        assert np.linalg.norm(p - target) < 0.02, (start, p, target)
        assert np.linalg.norm(stereo[P.STEREO_X] - _ball_truth(cs, context)) < 0.01


def _palm_down_posture(cs, xy, yaw, hand_q, clearance=0.001):
    """Arm posture (IK) that holds the palm face down with the fingertips on the table."""
    from pydrake.math import RollPitchYaw, RotationMatrix
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    from dexter_drake.resources import set_positions

    plant = cs.station.plant
    res = cs.station.info.resources
    pc = plant.CreateDefaultContext()
    set_positions(plant, pc, res["right_hand"], hand_q)
    palm = plant.GetFrameByName("palm", res["right_hand"].model_instance)
    tip = plant.GetFrameByName("finger3_tip", res["right_hand"].model_instance)
    height = plant.CalcRelativeTransform(pc, palm, tip).multiply([0.0, 0.0, 0.006])[2]
    z = TABLE_TOP + 0.0085 - clearance + height
    ik = InverseKinematics(plant, pc)
    ik.AddPositionConstraint(palm, [0, 0, 0], plant.world_frame(), [xy[0] - 1e-3, xy[1] - 1e-3, z - 1e-3],
                             [xy[0] + 1e-3, xy[1] + 1e-3, z + 1e-3])
    ik.AddOrientationConstraint(palm, RotationMatrix(), plant.world_frame(),
                                RotationMatrix(RollPitchYaw(math.pi, 0.0, yaw)), 0.02)
    q = ik.q()
    prog = ik.get_mutable_prog()
    q0 = plant.GetPositions(pc)
    free = set(res["right_arm"].position_indices.tolist())
    for i in range(plant.num_positions()):
        if i not in free:
            prog.AddBoundingBoxConstraint(q0[i], q0[i], q[i])
    prog.SetInitialGuess(q, q0)
    result = Solve(prog)
    return result.is_success(), result.GetSolution(q)[res["right_arm"].position_indices]


@pytest.mark.physics
@pytest.mark.render
def test_touch_from_random_starts_presses_on_the_table(rig):
    """The palm is held face down just above the table and its reference set 5 mm lower, so
    the arm lowers the open fingers onto the table; touch then regulates the fingertip forces.
    Touch is undefined ("-") until a fingertip meets the table, so X -> (-) -> 0 -> 1."""
    cs, simulator, context = rig
    rng = np.random.default_rng(12)
    params = cs.controllers["touch"].law.params
    integrator = cs.references["right_arm"]
    done = 0
    while done < STARTS:
        hand = np.array([rng.uniform(0.0, 0.3), *([rng.uniform(0.15, 0.35)] * 3)])
        xy, yaw = [rng.uniform(0.45, 0.7), rng.uniform(-0.35, -0.05)], rng.uniform(-0.5, 0.5)
        ok, arm = _palm_down_posture(cs, xy, yaw, hand, clearance=-0.003)
        ok_low, arm_low = _palm_down_posture(cs, xy, yaw, hand, clearance=0.005)
        if not (ok and ok_low):
            continue
        _start(rig, arm=arm, hand=hand)
        integrator.set_reference(integrator.GetMyMutableContextFromRoot(context), arm_low)
        seq = _run(rig, "touch", settle=0.0)
        assert _collapse(seq) in ("X01", "X-01"), (done, _collapse(seq))
        forces = np.linalg.norm(_out(cs, context, "right_hand.fingertip_forces").reshape(3, 3), axis=1)
        assert forces.max() > params.contact_threshold, (done, forces)
        # And touch regulates: some fingertip presses with the reference force (a finger at a
        # joint limit, or one that closed on nothing, cannot).
        assert np.min(np.abs(forces - params.reference_force)) < 0.5, (done, forces)
        done += 1


@pytest.mark.physics
@pytest.mark.render
def test_removed_stimulus_gives_undefined_zero_output_and_no_nan(rig):
    cs, simulator, context = rig
    rng = np.random.default_rng(13)
    ball = np.array([0.8, 0.1, TABLE_TOP + BALL_RADIUS])
    _start(rig, ball=ball, head=_looking_at(ball, rng, 0.1))
    seq = _run(rig, "track.red", also=("reach.red", "saccade"))
    assert seq[-1] == Predicate.QUIESCENT
    cs.station.park_object(context, "red_ball")  # the ball taken out of view
    simulator.AdvanceTo(context.get_time() + 0.5)
    for key in ("track.red", "reach.red"):
        assert cs.predicate(context, key) == Predicate.UNDEFINED, key
        ctrl = cs.controllers[key]
        sub = ctrl.GetMyContextFromRoot(context)
        assert np.all(np.asarray(ctrl.GetOutputPort("delta_tau").Eval(sub)) == 0.0), key
        assert ctrl.GetOutputPort("phi").Eval(sub)[0] == 0.0
    # The saccade still runs ("0": searching), and nothing anywhere is NaN.
    assert cs.predicate(context, "saccade") in (Predicate.TRANSIENT, Predicate.QUIESCENT)
    _assert_no_nan(cs, context)


def _assert_no_nan(cs, context):
    from pydrake.systems.framework import PortDataType

    checked = 0
    for system in [*cs.controllers.values(), *cs.predicates.values(), cs.perception,
                   cs.head.composite, cs.limb.composite, *cs.references.values()]:
        sub = system.GetMyContextFromRoot(context)
        for i in range(system.num_output_ports()):
            port = system.get_output_port(i)
            if port.get_data_type() == PortDataType.kVectorValued:
                value = np.asarray(port.Eval(sub))
                assert np.all(np.isfinite(value)), (system.get_name(), port.get_name())
                checked += 1
    assert checked > 20


@pytest.mark.physics
@pytest.mark.render
def test_blank_images_and_nan_sigma_leave_no_nan(rig):
    """With every camera image blank (nothing to see) and a NaN fed to a controller, outputs stay finite."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    cs, simulator, context = rig
    _start(rig, head=np.array([math.pi / 2 - 0.05, 0.3]))  # looking away, up: no ball, no table
    for key in cs.keys:
        cs.enable(context, key, True)
    simulator.AdvanceTo(0.5)
    for c in ("red",):
        for port in ("left_blob", "right_blob", "stereo"):
            assert _out(cs, context, f"perception.{c}.{port}")[0] == 0.0
    _assert_no_nan(cs, context)
    # A NaN sigma straight into a controller: undefined, zero output.
    from dexter_drake.control_laws import ReachLaw
    from dexter_drake.systems.controllers import Controller

    dut = Controller(ReachLaw(7), 0.04)
    ctx = dut.CreateDefaultContext()
    dut.GetInputPort("enable").FixValue(ctx, [1.0])
    sigma = np.zeros(P.STEREO_SIZE)
    sigma[P.STEREO_FOUND] = 1.0
    sigma[P.STEREO_X] = [np.nan, 0.0, 0.0]
    dut.GetInputPort("sigma").FixValue(ctx, sigma)
    dut.GetInputPort("hand_pose").FixValue(ctx, np.zeros(12))
    dut.GetInputPort("hand_jacobian").FixValue(ctx, np.ones(42))
    assert dut.GetOutputPort("defined").Eval(ctx)[0] == 0.0
    assert np.all(dut.GetOutputPort("delta_tau").Eval(ctx) == 0.0)
    assert dut.GetOutputPort("phi").Eval(ctx)[0] == 0.0


@pytest.mark.physics
@pytest.mark.render
def test_station_perception_matches_ground_truth(rig):
    cs, simulator, context = rig
    rng = np.random.default_rng(14)
    plant = cs.station.plant
    for trial in range(6):
        ball = np.array([rng.uniform(0.6, 0.9), rng.uniform(-0.35, 0.35), TABLE_TOP + BALL_RADIUS])
        # Verged cameras, each at its own angle: triangulation uses the kinematics' camera poses.
        _start(rig, ball=ball, head=_looking_at(ball, rng, 0.05, vergence=rng.uniform(0.0, 0.25, size=2)))
        simulator.AdvanceTo(0.25)
        stereo = _out(cs, context, "perception.red.stereo")
        assert stereo[P.STEREO_FOUND] == 1.0, trial
        truth = _ball_truth(cs, context)
        distance = np.linalg.norm(truth - np.array([0.0, 0.0, 1.5]))
        assert 0.8 < distance < 1.3
        assert np.linalg.norm(stereo[P.STEREO_X] - truth) < 0.01, (trial, stereo[P.STEREO_X], truth)
        # Each centroid within the pixel size of 1 cm at the ball's depth of the true centre's projection.
        for side in ("left", "right"):
            X_WC = cs.diagram.GetOutputPort(f"{side}_camera.pose").Eval(context)
            p_C = X_WC.inverse().multiply(truth)
            blob = _out(cs, context, f"perception.red.{side}_blob")
            assert np.linalg.norm(blob[P.BLOB_U:P.BLOB_V + 1] - CAMERA.project(p_C)) < CAMERA.focal * 0.01 / p_C[2]
        assert stereo[P.STEREO_VOLUME] == pytest.approx(4 / 3 * math.pi * BALL_RADIUS ** 3, rel=0.35)
    # A rolling ball: the triangulated velocity within 10 % of the true one. The ball's
    # rolling resistance is switched off in this context, so it rolls at a steady speed
    # (the velocity filter lags a decelerating ball).
    ball = np.array([0.8, -0.2, TABLE_TOP + BALL_RADIUS])
    _start(rig, ball=ball, head=_looking_at(np.array([0.8, 0.0, 0.79]), rng, 0.0))
    body = plant.GetBodyByName("red_ball")
    from dexter_drake.dexter_model import FLOATING_SUFFIX
    joint = plant.GetJointByName(f"red_ball{FLOATING_SUFFIX}", body.model_instance())
    joint.SetDampingVector(cs.station.plant_context(context), np.zeros(6))
    v = np.array([0.0, 0.2, 0.0])
    from pydrake.multibody.math import SpatialVelocity
    omega = np.cross(np.array([0.0, 0.0, 1.0]), v) / BALL_RADIUS  # rolling without slipping
    plant.SetFreeBodySpatialVelocity(cs.station.plant_context(context), body, SpatialVelocity(omega, v))
    simulator.AdvanceTo(1.2)
    stereo = _out(cs, context, "perception.red.stereo")
    true_v = plant.EvalBodySpatialVelocityInWorld(cs.station.plant_context(context), body).translational()
    assert stereo[P.STEREO_FOUND] == 1.0
    assert np.linalg.norm(stereo[P.STEREO_XDOT] - true_v) <= 0.1 * np.linalg.norm(true_v), \
        (stereo[P.STEREO_XDOT], true_v)


# ------------------------------------------------------------------------------------------------
# Composition on the analysis loops (controller + motor-unit model + kinematics): fast, no physics.
# ------------------------------------------------------------------------------------------------

def _simulate_arm(levels, seconds=4.0, period=0.04):
    """Runs reach (and optionally joint limits below it) on the WAM model; returns phi traces."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dexter_drake.diagrams import stability_loops as L
    from dexter_drake.resources import ARM_JOINTS
    from dexter_drake.systems.analysis_models import MotorUnitModel
    from dexter_drake.control_config import Gains
    from dexter_drake.control_laws import JointLimitLaw, ReachLaw
    from dexter_drake.systems.controllers import Controller, LevelSpec, PrioritizedComposite
    from dexter_drake.systems.kinematics import FramePoint, ResourceKinematics

    plant = L.arm_hand_plant()
    inst = plant.GetModelInstanceByName("right_arm")
    lo = np.array([plant.GetJointByName(j, inst).position_lower_limits()[0] for j in ARM_JOINTS])
    hi = np.array([plant.GetJointByName(j, inst).position_upper_limits()[0] for j in ARM_JOINTS])
    posture = np.array([0.3, 0.6, 0.0, 1.6, 0.0, 0.4, 0.0])
    start = posture + np.array([0.4, -0.3, 0.5, -0.4, 0.3, 0.3, 0.2])
    context = plant.CreateDefaultContext()
    L.set_arm(plant, context, posture)
    target = plant.GetFrameByName("palm_face", plant.GetModelInstanceByName("right_hand")).CalcPoseInWorld(
        context).translation()
    b = DiagramBuilder()
    kin = b.AddSystem(ResourceKinematics(plant, ARM_JOINTS, [FramePoint("hand", "palm_face", "right_hand")],
                                         model_instance="right_arm"))
    reach = b.AddSystem(Controller(ReachLaw(7, gains=Gains(0.08, 0.03, 0.05)), period))
    limits = b.AddSystem(Controller(JointLimitLaw(lo, hi), period))
    one = b.AddSystem(ConstantVectorSource([1.0]))
    b.Connect(one.get_output_port(), reach.GetInputPort("enable"))
    b.Connect(one.get_output_port(), limits.GetInputPort("enable"))
    stereo = np.zeros(P.STEREO_SIZE)
    stereo[P.STEREO_FOUND], stereo[P.STEREO_X] = 1.0, target
    b.Connect(b.AddSystem(ConstantVectorSource(stereo)).get_output_port(), reach.GetInputPort("sigma"))
    b.Connect(kin.GetOutputPort("hand_pose"), reach.GetInputPort("hand_pose"))
    b.Connect(kin.GetOutputPort("hand_jacobian"), reach.GetInputPort("hand_jacobian"))
    specs = [LevelSpec("reach", 3, tuple(range(7)))] + ([LevelSpec("limits", 7, tuple(range(7)))] if levels > 1 else [])
    comp = b.AddSystem(PrioritizedComposite(7, specs))
    for name, c in (("reach", reach), ("limits", limits))[:levels]:
        b.Connect(c.GetOutputPort("delta_tau"), comp.GetInputPort(f"{name}_delta_tau"))
        b.Connect(c.GetOutputPort("task_jacobian"), comp.GetInputPort(f"{name}_task_jacobian"))
        b.Connect(c.GetOutputPort("defined"), comp.GetInputPort(f"{name}_defined"))
    motor = b.AddSystem(MotorUnitModel(7, period, L.MOTOR_BANDWIDTH))
    b.Connect(motor.GetOutputPort("position_measured"), kin.get_input_port())
    b.Connect(motor.GetOutputPort("position_measured"), limits.GetInputPort("sigma"))
    b.Connect(comp.get_output_port(), motor.GetInputPort("delta_tau"))
    diagram = b.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    motor.set_positions(motor.GetMyMutableContextFromRoot(ctx), start)
    sim.Initialize()
    trace = []
    for k in range(int(seconds / period)):
        sim.AdvanceTo((k + 1) * period)
        trace.append((reach.GetOutputPort("phi").Eval(reach.GetMyContextFromRoot(ctx))[0],
                      limits.GetOutputPort("phi").Eval(limits.GetMyContextFromRoot(ctx))[0]))
    return np.array(trace)


def _settling_step(phi, fraction=1e-3):
    below = np.nonzero(phi < fraction * phi[0])[0]
    return int(below[0]) if below.size else len(phi)


def test_superior_converges_as_fast_with_an_inferior_and_the_inferior_descends():
    alone = _simulate_arm(levels=1)
    composite = _simulate_arm(levels=2)
    t_alone, t_comp = _settling_step(alone[:, 0]), _settling_step(composite[:, 0])
    assert t_alone < len(alone)  # it converges at all
    assert abs(t_comp - t_alone) <= 0.1 * t_alone, (t_alone, t_comp)
    # The inferior (joint limits) still descends, in the reach's null space.
    assert composite[t_comp, 1] < composite[0, 1]
    assert composite[t_comp, 1] < alone[t_alone, 1]


def _head_model():
    from dexter_drake.diagrams import stability_loops as L
    from dexter_drake.scenario import Layout, Scenario

    return L.head_plant(Layout()), L.camera_model(Scenario())


def _track_open_loop(target):
    """q -> (phi, delta_tau, task Jacobian) of the head layer's track on the head model, target fixed."""
    from dexter_drake.control_config import HeadControl
    from dexter_drake.diagrams import stability_loops as L

    plant, camera = _head_model()
    loop = L.head_loop(HeadControl(), plant, camera, target, enabled=("track",), closed=False)
    diagram, track = loop.diagram, loop.head.tracks["track"]
    context = diagram.CreateDefaultContext()

    def evaluate(q):
        diagram.get_input_port(0).FixValue(context, np.asarray(q, dtype=float))
        sub = track.GetMyContextFromRoot(context)
        out = [np.array(track.GetOutputPort(p).Eval(sub)) for p in ("phi", "delta_tau", "task_jacobian")]
        return float(out[0][0]), out[1], out[2].reshape(4, 4)

    return plant, evaluate


def test_track_law_needs_vergence_to_centre_both_images():
    from dexter_drake.app import stability

    q = np.array([0.1, -0.4, 0.0, 0.0])  # parallel cameras
    plant, camera = _head_model()
    verged = np.array([0.1, -0.4, math.atan(0.11 / 0.7), math.atan(0.11 / 0.7)])
    target = stability._centred_target(plant, camera, verged)  # 0.7 m ahead, on the midline
    _, evaluate = _track_open_loop(target)
    phi_fix, delta_fix, J = evaluate(verged)
    assert phi_fix < 1e-12 and np.allclose(delta_fix, 0.0, atol=1e-12)
    # 4 residuals [u_L, v_L, u_R, v_R] over 4 joints; each vergence moves only its own image.
    np.testing.assert_array_equal(J[2:, 2], 0.0)
    np.testing.assert_array_equal(J[:2, 3], 0.0)
    assert abs(J[0, 2]) > 100.0 and abs(J[2, 3]) > 100.0
    # With parallel cameras the disparity (f b / z, ~80 px here) keeps phi far from 0 even
    # where pan/tilt centre the pair's midpoint; the step turns both cameras inwards.
    phi, delta, _ = evaluate(q)
    assert phi > 0.5 * 2 * 30.0 ** 2
    assert delta[2] > 0.0 and delta[3] > 0.0
    # Descending from there reaches the fixation (both images centred).
    for _ in range(60):
        phi, delta, _ = evaluate(q)
        q = q + delta
    assert phi < 0.5


def test_saccade_holds_neutral_vergence_and_leaves_it_out_of_the_gaze():
    from dexter_drake.resources import NEUTRAL_VERGENCE
    from dexter_drake.control_laws import SaccadeLaw

    dut = SaccadeLaw(4, retarget=False, target=(0.3, -0.4))
    assert dut.m == 4 and dut.vergence == [2, 3]
    defined, phi, grad, J = dut.evaluate({"sigma": np.array([0.3, -0.4, 0.4, -0.2])}, np.zeros(0))
    assert defined
    np.testing.assert_array_equal(J[:2, 2:], 0.0)  # pan/tilt rows: zero vergence columns
    np.testing.assert_array_equal(J[2:], [[0, 0, 1, 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(grad, [0.0, 0.0, 0.4 - NEUTRAL_VERGENCE, -0.2 - NEUTRAL_VERGENCE])
    _, phi0, _, _ = dut.evaluate({"sigma": np.array([0.3, -0.4, NEUTRAL_VERGENCE, NEUTRAL_VERGENCE])},
                                 np.zeros(0))
    assert phi0 == 0.0 and phi > 0.0
