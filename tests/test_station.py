"""The station Diagram: ports, motor units, cameras, fingertip contact, scene helpers."""

import math

import numpy as np
import pytest

from dexter_drake import resources
from dexter_drake.colours import COLOURS
from dexter_drake.scenario import resolve_scenario

EXPECTED_INPUTS = {f"{r}.position" for r in resources.RESOURCE_NAMES}
EXPECTED_OUTPUTS = (
    {f"{r}.{s}" for r in resources.RESOURCE_NAMES
     for s in ("position_measured", "velocity_estimated", "state_estimated")}
    | {f"{c}.{s}" for c in ("left_camera", "right_camera") for s in ("rgb_image", "depth_image", "pose")}
    | {"left_hand.fingertip_forces", "right_hand.fingertip_forces", "contact_results",
       "plant_state", "query_object", "object_poses"})


def _station(name="station", **kwargs):
    from dexter_drake.diagrams.station import make_station

    return make_station(resolve_scenario(name), **kwargs)


def _simulator(station, context):
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(station.diagram, context)
    simulator.Initialize()
    return simulator


def _hsv_mask(rgb, colour_name):
    """Pixels whose HSV lies in the colour class's band (independent of perception)."""
    from matplotlib.colors import rgb_to_hsv

    cls = COLOURS[colour_name]
    hsv = rgb_to_hsv(rgb[:, :, :3].astype(float) / 255.0)
    hue = hsv[:, :, 0] * 360.0
    lo, hi = cls.hue_range_deg
    in_band = (hue >= lo) & (hue <= hi) if lo <= hi else (hue >= lo) | (hue <= hi)
    return in_band & (hsv[:, :, 1] >= cls.min_saturation) & (hsv[:, :, 2] >= cls.min_value)


def _project(camera, X_WC, p_W):
    p_C = X_WC.inverse().multiply(np.asarray(p_W, dtype=float))
    uvw = camera.K @ p_C
    return p_C[2], uvw[0] / uvw[2], uvw[1] / uvw[2]


def test_ports_and_info():
    dut = _station(cameras=True)
    d = dut.diagram
    inputs = {d.get_input_port(i).get_name() for i in range(d.num_input_ports())}
    outputs = {d.get_output_port(i).get_name() for i in range(d.num_output_ports())}
    assert inputs == EXPECTED_INPUTS
    assert outputs == EXPECTED_OUTPUTS
    for name, res in dut.info.resources.items():
        assert d.GetInputPort(f"{name}.position").size() == res.size
        assert d.GetOutputPort(f"{name}.state_estimated").size() == 2 * res.size
    assert d.GetOutputPort("left_hand.fingertip_forces").size() == 9
    assert d.GetOutputPort("object_poses").size() == 7 * len(dut.info.object_names)
    cam = dut.info.cameras["left_camera"]
    assert (cam.width, cam.height) == (320, 240)
    assert cam.fy == pytest.approx(120.0 / math.tan(0.45))
    assert dut.info.ball_names == ("red_ball", "yellow_ball", "blue_ball")


def test_no_motor_units_takes_raw_actuation():
    dut = _station(motor_units=False, cameras=False)
    d = dut.diagram
    assert [d.get_input_port(i).get_name() for i in range(d.num_input_ports())] == ["actuation"]
    assert d.GetInputPort("actuation").size() == 26  # 7 + 7 + 4 + 4 + 4 (pan, tilt, two vergences)


@pytest.mark.physics
def test_gravity_hold_keeps_both_arms_within_2mm():
    dut = _station(cameras=False)
    context = dut.diagram.CreateDefaultContext()
    dut.hold(context)
    simulator = _simulator(dut, context)
    plant, plant_context = dut.plant, dut.plant_context(context)
    frames = [(arm, f) for arm in resources.ARMS for f in ("flange", "palm")]
    start = {k: resources.frame_pose(plant, plant_context, dut.info.resources[k[0]], k[1]).translation()
             for k in frames}
    worst = 0.0
    for k in range(1, 41):
        simulator.AdvanceTo(0.05 * k)
        for key in frames:
            p = resources.frame_pose(plant, plant_context, dut.info.resources[key[0]], key[1]).translation()
            worst = max(worst, float(np.linalg.norm(p - start[key])))
    assert context.get_time() == pytest.approx(2.0)
    assert worst < 0.002


@pytest.mark.physics
def test_step_settles_within_1_percent_without_saturating():
    dut = _station(cameras=False)
    context = dut.diagram.CreateDefaultContext()
    res = dut.info.resources
    step = 0.1
    targets = {arm: res[arm].home + step for arm in resources.ARMS}
    dut.hold(context, targets)
    simulator = _simulator(dut, context)
    plant, plant_context = dut.plant, dut.plant_context(context)
    peak = {arm: np.zeros(7) for arm in resources.ARMS}
    settled_after = 0.0
    for k in range(1, 401):
        simulator.AdvanceTo(0.005 * k)
        u = plant.get_net_actuation_output_port().Eval(plant_context)
        error = 0.0
        for arm in resources.ARMS:
            peak[arm] = np.maximum(peak[arm], np.abs(u[res[arm].actuator_indices]))
            q = dut.diagram.GetOutputPort(f"{arm}.position_measured").Eval(context)
            error = max(error, float(np.max(np.abs(q - targets[arm]))))
        if error > 0.01 * step:
            settled_after = context.get_time()
    assert settled_after < 1.5
    for arm in resources.ARMS:
        assert np.all(peak[arm] < 0.95 * res[arm].effort_limit), (arm, peak[arm])


@pytest.mark.physics
def test_hand_distal_joints_follow_inner_joints():
    dut = _station(cameras=False)
    context = dut.diagram.CreateDefaultContext()
    hand = dut.info.resources["left_hand"]
    command = np.array([0.3, 1.2, 0.9, 0.6])
    dut.hold(context, {"left_hand": command})
    _simulator(dut, context).AdvanceTo(1.5)
    plant, plant_context = dut.plant, dut.plant_context(context)
    q = resources.get_positions(plant, plant_context, hand)
    np.testing.assert_allclose(q, command, atol=0.03)
    for follower, leader, ratio, offset in resources.HAND_COUPLERS:
        qf = plant.GetJointByName(follower, hand.model_instance).get_angle(plant_context)
        ql = plant.GetJointByName(leader, hand.model_instance).get_angle(plant_context)
        assert qf == pytest.approx(ratio * ql + offset, abs=1e-3)


@pytest.mark.render
def test_cameras_see_each_ball_where_projection_predicts():
    dut = _station(cameras=True)
    context = dut.diagram.CreateDefaultContext()
    dut.hold(context)
    _simulator(dut, context).AdvanceTo(0.002)  # the cameras sample at t = 0
    plant_context = dut.plant_context(context)
    balls = {o.name: o for o in dut.info.scenario.objects if o.shape == "ball"}
    for camera_name, camera in dut.info.cameras.items():
        rgb = np.array(dut.diagram.GetOutputPort(f"{camera_name}.rgb_image").Eval(context).data)
        X_WC = dut.diagram.GetOutputPort(f"{camera_name}.pose").Eval(context)
        X_check = resources.frame_pose(dut.plant, plant_context, dut.info.resources["head"], camera_name)
        np.testing.assert_allclose(X_WC.GetAsMatrix4(), X_check.GetAsMatrix4(), atol=1e-9)
        depth = np.array(dut.diagram.GetOutputPort(f"{camera_name}.depth_image").Eval(context).data)
        for name, ball in balls.items():
            mask = _hsv_mask(rgb, ball.colour)
            assert mask.sum() > 30, f"{name} not seen by {camera_name}"
            rows, cols = np.nonzero(mask)
            z, u, v = _project(camera, X_WC, ball.position)
            assert abs(cols.mean() - u) < 3.0 and abs(rows.mean() - v) < 3.0, (name, camera_name)
            # The right hue at the predicted pixel, and no other colour there.
            ui, vi = int(round(u)), int(round(v))
            assert mask[vi, ui]
            for other in COLOURS:
                if other != ball.colour:
                    assert not _hsv_mask(rgb, other)[vi, ui]
            # Depth at the centre: the ball's near surface.
            assert depth[vi, ui, 0] == pytest.approx(z - ball.size[0], abs=0.01)


@pytest.mark.render
def test_a_parked_ball_is_absent_and_a_moved_ball_is_where_it_was_put():
    from scipy.ndimage import binary_opening

    dut = _station(cameras=True)
    context = dut.diagram.CreateDefaultContext()
    dut.hold(context)
    dut.park_object(context, "yellow_ball")
    new_red = np.array([0.45, 0.05, 0.79])
    dut.set_object_position(context, "red_ball", new_red)
    _simulator(dut, context).AdvanceTo(0.002)
    for camera_name, camera in dut.info.cameras.items():
        rgb = np.array(dut.diagram.GetOutputPort(f"{camera_name}.rgb_image").Eval(context).data)
        # An opening removes the one-pixel fringe where red meets green and
        # blends to a yellow hue; a ball is a blob of hundreds of pixels.
        blob = binary_opening(_hsv_mask(rgb, "yellow"), structure=np.ones((3, 3)))
        assert blob.sum() == 0, f"parked ball visible in {camera_name}"
        rows, cols = np.nonzero(_hsv_mask(rgb, "red"))
        X_WC = dut.diagram.GetOutputPort(f"{camera_name}.pose").Eval(context)
        _, u, v = _project(camera, X_WC, new_red)
        assert abs(cols.mean() - u) < 3.0 and abs(rows.mean() - v) < 3.0


@pytest.mark.physics
def test_scene_helpers_leave_balls_at_rest():
    from dexter_drake.systems.ground_truth import unpack_object_poses

    dut = _station(cameras=False)
    context = dut.diagram.CreateDefaultContext()
    dut.hold(context)
    target = np.array([0.55, -0.10, 0.79])
    dut.set_object_position(context, "blue_ball", target)
    dut.park_object(context, "red_ball")
    _simulator(dut, context).AdvanceTo(0.3)
    poses = unpack_object_poses(dut.diagram.GetOutputPort("object_poses").Eval(context),
                                dut.info.object_names)
    np.testing.assert_allclose(poses["blue_ball"].translation(), target, atol=2e-3)
    park = dut.info.scene.park_positions["red_ball"]
    np.testing.assert_allclose(poses["red_ball"].translation(), park, atol=2e-3)
    assert park[0] < -1.0  # behind the robot
    np.testing.assert_allclose(poses["table"].translation(), [0.62, 0.0, 0.75], atol=1e-12)
    with pytest.raises(ValueError):
        dut.set_object_position(context, "table", target)
    with pytest.raises(ValueError):
        dut.set_object_position(context, "blue_ball", [np.nan, 0.0, 0.8])


def test_rolling_damping_gives_the_time_constant():
    from dexter_drake.dexter_model import rolling_damping

    d = rolling_damping(0.1, 0.04, 0.2)
    assert d == pytest.approx(1.4 * 0.1 * 0.04 ** 2 / 0.2)
    with pytest.raises(ValueError):
        rolling_damping(0.1, 0.0)


@pytest.mark.physics
def test_a_pushed_ball_rolls_a_few_centimetres_and_stops():
    """Rolling resistance: 0.1 m/s of rolling dies within 0.2 s * 0.1 m/s = 2 cm
    (plus the slip while the contact settles); without it the ball keeps going."""
    from dexter_drake.dexter_model import FLOATING_SUFFIX
    from dexter_drake.systems.ground_truth import unpack_object_poses

    dut = _station(cameras=False)
    context = dut.diagram.CreateDefaultContext()
    dut.hold(context)
    start = np.array([0.55, -0.10, 0.79])
    dut.set_object_position(context, "blue_ball", start)
    plant_context = dut.plant.GetMyMutableContextFromRoot(context)
    instance = dut.plant.GetModelInstanceByName("blue_ball")
    joint = dut.plant.GetJointByName(f"blue_ball{FLOATING_SUFFIX}", instance)
    v = 0.1
    joint.set_translational_velocity(plant_context, [v, 0.0, 0.0])
    joint.set_angular_velocity(plant_context, [0.0, v / 0.04, 0.0])  # rolling without slip along +x
    simulator = _simulator(dut, context)
    simulator.AdvanceTo(1.0)
    poses = unpack_object_poses(dut.diagram.GetOutputPort("object_poses").Eval(context), dut.info.object_names)
    rolled = poses["blue_ball"].translation() - start
    assert 0.005 < rolled[0] < 0.04, rolled
    assert abs(rolled[1]) < 0.005 and abs(rolled[2]) < 2e-3
    speed = np.linalg.norm(joint.get_translational_velocity(dut.plant.GetMyContextFromRoot(context)))
    assert speed < 0.005  # at rest after five time constants


def _ik_fingertip(plant, res, arm, hand, tip, p_target, q_seed):
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    ik = InverseKinematics(plant, with_joint_limits=True)
    q = ik.q()
    others = np.ones(plant.num_positions(), bool)
    others[res[arm].position_indices] = False
    ik.prog().AddBoundingBoxConstraint(q_seed[others], q_seed[others], q[others])
    frame = resources.get_frame(plant, res[hand], tip)
    ik.AddPositionConstraint(frame, [0.0, 0.0, 0.006], plant.world_frame(), p_target - 1e-4, p_target + 1e-4)
    palm = resources.get_frame(plant, res[arm], "palm")
    ik.AddAngleBetweenVectorsConstraint(palm, [0, 0, 1], plant.world_frame(), [0, 0, -1], 0, 0.5)
    ik.prog().AddQuadraticErrorCost(np.eye(7), q_seed[res[arm].position_indices],
                                    q[res[arm].position_indices])
    result = Solve(ik.prog(), q_seed)
    assert result.is_success()
    return result.GetSolution(q)[res[arm].position_indices]


@pytest.mark.physics
def test_fingertip_pressed_on_table_reads_force_and_free_space_reads_zero():
    dut = _station(cameras=False)
    plant, res = dut.plant, dut.info.resources
    context = dut.diagram.CreateDefaultContext()
    hand = [0.0, 0.2, 0.2, 0.2]  # fingers nearly straight: the tips lead
    dut.set_positions(context, "right_hand", hand)
    q_seed = plant.GetPositions(dut.plant_context(context))
    # Right hand, finger 3's load cell (sphere centre 6 mm up the tip body,
    # radius 10 mm): 2 cm above the table top, then commanded 1 cm into it.
    xy = np.array([0.45, -0.35])
    top = 0.75 + 0.010
    q_above = _ik_fingertip(plant, res, "right_arm", "right_hand", "finger3_tip",
                            np.array([*xy, top + 0.02]), q_seed)
    q_press = _ik_fingertip(plant, res, "right_arm", "right_hand", "finger3_tip",
                            np.array([*xy, top - 0.01]), q_seed)
    dut.set_positions(context, "right_arm", q_above)
    dut.hold(context, {"right_arm": q_above, "right_hand": hand})
    simulator = _simulator(dut, context)
    simulator.AdvanceTo(0.3)
    free = dut.diagram.GetOutputPort("right_hand.fingertip_forces").Eval(context)
    np.testing.assert_array_equal(free, np.zeros(9))
    dut.diagram.GetInputPort("right_arm.position").FixValue(context, q_press)
    simulator.AdvanceTo(1.5)
    dut_forces = dut.diagram.GetOutputPort("right_hand.fingertip_forces").Eval(context).reshape(3, 3)
    assert dut_forces[2, 2] > 0.5, dut_forces  # the table pushes finger 3 up
    assert np.all(np.isfinite(dut_forces))
    np.testing.assert_array_equal(
        dut.diagram.GetOutputPort("left_hand.fingertip_forces").Eval(context), np.zeros(9))


@pytest.mark.physics
def test_set_positions_moves_the_motor_units_reference_too():
    dut = _station(cameras=False)
    context = dut.diagram.CreateDefaultContext()
    res = dut.info.resources["left_arm"]
    q = res.home + np.array([0.2, -0.1, 0.1, -0.2, 0.1, 0.1, 0.3])
    dut.set_positions(context, "left_arm", q)
    dut.hold(context, {"left_arm": q})
    _simulator(dut, context).AdvanceTo(0.5)
    # Held where it was put: the reference did not start from home.
    np.testing.assert_allclose(
        dut.diagram.GetOutputPort("left_arm.position_measured").Eval(context), q, atol=1e-3)
    assert np.max(np.abs(dut.diagram.GetOutputPort("left_arm.velocity_estimated").Eval(context))) < 1e-2


@pytest.mark.render
def test_unsampled_depth_is_rendered_on_read_at_the_current_state():
    from pydrake.systems.analysis import Simulator

    from dexter_drake.diagrams.station import make_station

    scenario = resolve_scenario("station")
    scenario.cameras.sample_depth = False
    dut = make_station(scenario)
    assert dut.diagram.GetSubsystemByName("left_camera").HasSubsystemNamed("depth_sample") is False
    context = dut.diagram.CreateDefaultContext()
    dut.hold(context)
    Simulator(dut.diagram, context).AdvanceTo(0.002)
    camera = dut.info.cameras["left_camera"]
    X_WC = dut.diagram.GetOutputPort("left_camera.pose").Eval(context)
    ball = np.array([0.58, 0.0, 0.79])
    z, u, v = _project(camera, X_WC, ball)
    depth = np.array(dut.diagram.GetOutputPort("left_camera.depth_image").Eval(context).data)
    assert depth[int(round(v)), int(round(u)), 0] == pytest.approx(z - 0.04, abs=0.01)
    # Moved after the last sample: an unsampled depth image sees it at once.
    dut.park_object(context, "yellow_ball")
    depth = np.array(dut.diagram.GetOutputPort("left_camera.depth_image").Eval(context).data)
    assert depth[int(round(v)), int(round(u)), 0] > z + 0.01  # now the table behind it
