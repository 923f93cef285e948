"""Dexter as a MultibodyPlant: structure, kinematics, limits, layout, resources."""

import math

import numpy as np
import pytest

from dexter_drake import dexter_model, resources
from dexter_drake.errors import ConfigError
from dexter_drake.sampled_world import in_reach, paper_calibration
from dexter_drake.scenario import SHIPPED, resolve_scenario

# dexter_parameters.md, "Barrett WAM 7-DOF": standard DH (a, alpha, d).
DH = [
    (0.0, -math.pi / 2, 0.0),
    (0.0, math.pi / 2, 0.0),
    (0.045, -math.pi / 2, 0.55),
    (-0.045, math.pi / 2, 0.0),
    (0.0, -math.pi / 2, 0.3),
    (0.0, math.pi / 2, 0.0),
    (0.0, 0.0, 0.06),
]
SHOULDER_ABOVE_BASE = 0.346
# dexter_parameters.md: joint limits (manual table 6) and effort limits (E).
ARM_LOWER = [-2.6, -2.0, -2.8, -0.9, -4.76, -1.6, -3.0]
ARM_UPPER = [2.6, 2.0, 2.8, 3.1, 1.24, 1.6, 3.0]
ARM_EFFORT = [60, 60, 45, 30, 10, 10, 5]
ARM_VELOCITY = 2.0
# BH8: spread 0..180 deg, inner 0..140 deg, distal 0..48 deg.
HAND_LOWER = [0.0, 0.0, 0.0, 0.0]
HAND_UPPER = [math.pi, math.radians(140), math.radians(140), math.radians(140)]
DISTAL_UPPER = math.radians(48)
# BiSight: pan +-90 deg, tilt -45..+30 deg.
# pan, tilt, left vergence, right vergence (vergence +-30 deg per camera).
HEAD_LOWER = [-math.pi / 2, -math.pi / 4, -math.pi / 6, -math.pi / 6]
HEAD_UPPER = [math.pi / 2, math.pi / 6, math.pi / 6, math.pi / 6]


def _dh(a, alpha, d, q):
    """Standard (Spong) DH: Rz(q) Tz(d) Tx(a) Rx(alpha), as a 4x4 matrix."""
    cq, sq, ca, sa = math.cos(q), math.sin(q), math.cos(alpha), math.sin(alpha)
    return np.array([
        [cq, -sq * ca, sq * sa, a * cq],
        [sq, cq * ca, -cq * sa, a * sq],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def _dh_flange_in_base(q):
    T = np.eye(4)
    T[2, 3] = SHOULDER_ABOVE_BASE
    for (a, alpha, d), qi in zip(DH, q):
        T = T @ _dh(a, alpha, d, qi)
    return T


@pytest.fixture(scope="module")
def station_plant():
    from pydrake.systems.framework import DiagramBuilder

    scenario = resolve_scenario("station")
    plant, scene_graph, scene = dexter_model.add_station_plant(DiagramBuilder(), scenario)
    return plant, scene, resources.make_resources(plant), scenario


def test_model_parses_with_expected_joints(station_plant):
    from pydrake.multibody.tree import RevoluteJoint

    plant, scene, res, _ = station_plant
    dut = res
    assert tuple(dut) == resources.RESOURCE_NAMES
    for arm in resources.ARMS:
        assert dut[arm].joint_names == tuple(f"joint{i}" for i in range(1, 8))
        assert dut[arm].size == 7
    for hand in resources.HANDS:
        instance = dut[hand].model_instance
        revolute = [plant.get_joint(j).name() for j in plant.GetJointIndices(instance)
                    if isinstance(plant.get_joint(j), RevoluteJoint)]
        assert sorted(revolute) == sorted(
            ["f1_spread", "f2_spread", "f1_inner", "f2_inner", "f3_inner",
             "f1_distal", "f2_distal", "f3_distal"])
        assert dut[hand].joint_names == ("f1_spread", "f1_inner", "f2_inner", "f3_inner")
        for tip in resources.FINGERTIP_BODIES:
            body = plant.GetBodyByName(tip, instance)
            assert plant.GetCollisionGeometriesForBody(body), f"{hand}/{tip} has no contact geometry"
    assert dut["head"].joint_names == ("pan", "tilt", "left_vergence", "right_vergence")
    # 26 actuators: 7 + 7 + 4 + 4 + 4.
    assert plant.num_actuators() == 26
    # The balls are free: each hangs from the world on a quaternion floating joint, which
    # carries its rolling resistance (dexter_model.rolling_damping), and nothing else is.
    from dexter_drake.dexter_model import rolling_damping

    free = sorted(plant.get_joint(j).child_body().name() for j in plant.GetJointIndices()
                  if plant.get_joint(j).type_name() == "quaternion_floating")
    assert free == sorted(scene.balls) == ["blue_ball", "red_ball", "yellow_ball"]
    for name in scene.balls:
        joint = plant.GetJointByName(f"{name}_floating", plant.GetModelInstanceByName(name))
        assert joint.parent_body().index() == plant.world_body().index()
        assert joint.default_angular_damping() == pytest.approx(rolling_damping(0.1, 0.04))
        assert joint.default_translational_damping() == 0.0
    assert not plant.GetFloatingBaseBodies()  # no joint Drake would add at Finalize


@pytest.mark.parametrize("arm", resources.ARMS)
def test_flange_forward_kinematics_matches_dh_product(station_plant, arm):
    plant, _, res, _ = station_plant
    dut = res[arm]
    context = plant.CreateDefaultContext()
    base = plant.GetFrameByName("base", dut.model_instance)
    flange = plant.GetFrameByName("flange", dut.model_instance)
    rng = np.random.default_rng(20090601)
    for _ in range(25):
        q = rng.uniform(dut.position_lower, dut.position_upper)
        resources.set_positions(plant, context, dut, q)
        X = flange.CalcPose(context, base).GetAsMatrix4()
        expected = _dh_flange_in_base(q)
        np.testing.assert_allclose(X[:3, 3], expected[:3, 3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(X[:3, :3], expected[:3, :3], rtol=0, atol=1e-9)


def test_limits_match_reference_table(station_plant):
    plant, _, res, _ = station_plant
    for arm in resources.ARMS:
        dut = res[arm]
        np.testing.assert_allclose(dut.position_lower, ARM_LOWER)
        np.testing.assert_allclose(dut.position_upper, ARM_UPPER)
        np.testing.assert_allclose(dut.effort_limit, ARM_EFFORT)
        np.testing.assert_allclose(dut.velocity_limit, ARM_VELOCITY)
    for hand in resources.HANDS:
        dut = res[hand]
        np.testing.assert_allclose(dut.position_lower, HAND_LOWER, atol=1e-3)
        np.testing.assert_allclose(dut.position_upper, HAND_UPPER, atol=1e-3)
        assert np.all(dut.effort_limit > 0)
        for f in (1, 2, 3):
            distal = plant.GetJointByName(f"f{f}_distal", dut.model_instance)
            assert distal.position_upper_limits()[0] == pytest.approx(DISTAL_UPPER, abs=2e-3)
    dut = res["head"]
    np.testing.assert_allclose(dut.position_lower, HEAD_LOWER)
    np.testing.assert_allclose(dut.position_upper, HEAD_UPPER)


def test_home_is_within_limits_and_in_front_above_table(station_plant):
    plant, _, res, scenario = station_plant
    context = plant.CreateDefaultContext()  # the plant's defaults are the home posture
    table = next(o for o in scenario.objects if o.shape == "table")
    for name, dut in res.items():
        assert np.all(dut.home >= dut.position_lower) and np.all(dut.home <= dut.position_upper)
        np.testing.assert_allclose(resources.get_positions(plant, context, dut), dut.home)
    for arm in resources.ARMS:
        palm = resources.frame_pose(plant, context, res[arm], "palm")
        p = palm.translation()
        assert p[0] > 0.3, "palm in front of the robot"
        assert abs(p[0] - table.position[0]) < 0.5 * table.size[0]
        assert 0.1 < p[2] - table.position[2] < 0.4, "palm above the table"
        assert palm.rotation().matrix()[2, 2] < -0.8, "palm faces down"


def _camera_pixel(plant, context, res, camera, p_W, width=320, height=240, fov_y=0.9):
    X_WC = resources.frame_pose(plant, context, res["head"], camera)
    p_C = X_WC.inverse().multiply(np.asarray(p_W, dtype=float))
    f = 0.5 * height / math.tan(0.5 * fov_y)
    return p_C[2], f * p_C[0] / p_C[2] + 0.5 * width - 0.5, f * p_C[1] / p_C[2] + 0.5 * height - 0.5


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_scenarios_visible_at_home_and_reachable_as_placed(name):
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve
    from pydrake.systems.framework import DiagramBuilder

    scenario = resolve_scenario(name)
    plant, _, scene = dexter_model.add_station_plant(DiagramBuilder(), scenario)
    res = resources.make_resources(plant)
    context = plant.CreateDefaultContext()
    q_home = plant.GetPositions(context)
    targets = []
    for obj in scenario.objects:
        p = np.array(obj.position, dtype=float)
        if obj.shape == "table":
            # The table's near half, where the balls are placed.
            p = p + np.array([-0.15, 0.0, 0.0])
        targets.append((obj.name, p))
    for obj_name, p in targets:
        for camera in ("left_camera", "right_camera"):
            depth, u, v = _camera_pixel(plant, context, res, camera, p)
            assert depth > 0 and 0 <= u < 320 and 0 <= v < 240, f"{obj_name} not in {camera} at home"
        reached = []
        for arm in resources.ARMS:
            dut = res[arm]
            ik = InverseKinematics(plant, with_joint_limits=True)
            q = ik.q()
            others = np.ones(plant.num_positions(), bool)
            others[dut.position_indices] = False
            ik.prog().AddBoundingBoxConstraint(q_home[others], q_home[others], q[others])
            palm = resources.get_frame(plant, dut, "palm")
            above = p + np.array([0.0, 0.0, 0.08])
            ik.AddPositionConstraint(palm, np.zeros(3), plant.world_frame(), above - 0.005, above + 0.005)
            ik.AddAngleBetweenVectorsConstraint(palm, [0, 0, 1], plant.world_frame(), [0, 0, -1], 0, 0.6)
            reached.append(Solve(ik.prog(), q_home).is_success())
        # Within the sampled world's reach radius both worlds must agree that a hand reaches
        # it; an object placed beyond it (the `unreachable` scenario's) must be out of reach.
        if in_reach(paper_calibration(), p):
            assert any(reached), f"{name}: {obj_name} is out of reach of both arms"
        else:
            assert not any(reached), f"{name}: {obj_name} is beyond reach_radius but an arm reaches it"


def test_layout_parameters_move_the_welds():
    from pydrake.systems.framework import DiagramBuilder

    scenario = resolve_scenario("station")
    scenario.layout.shoulder_spacing = 0.90
    scenario.layout.shoulder_height = 1.05
    scenario.layout.camera_baseline = 0.30
    scenario.layout.tilt_above_pan = 0.12
    scenario.layout.pan_above_shoulders = 0.25
    plant, _, _ = dexter_model.add_station_plant(DiagramBuilder(), scenario)
    dut = resources.make_resources(plant)
    context = plant.CreateDefaultContext()
    for side, sign in (("left", 1), ("right", -1)):
        shoulder = plant.GetFrameByName("dh_base", dut[f"{side}_arm"].model_instance)
        np.testing.assert_allclose(shoulder.CalcPoseInWorld(context).translation(),
                                   [0.0, sign * 0.45, 1.05], atol=1e-12)
    head = dut["head"]
    resources.set_positions(plant, context, head, [0.0, 0.0, 0.0, 0.0])
    left = resources.frame_pose(plant, context, head, "left_camera").translation()
    right = resources.frame_pose(plant, context, head, "right_camera").translation()
    assert np.linalg.norm(left - right) == pytest.approx(0.30, abs=1e-12)
    tilt = plant.GetBodyByName("tilt_link", head.model_instance).EvalPoseInWorld(context)
    assert tilt.translation()[2] == pytest.approx(1.05 + 0.25 + 0.12, abs=1e-12)


def test_bad_layout_is_a_config_error():
    from pydrake.multibody.plant import MultibodyPlant

    scenario = resolve_scenario("station")
    scenario.layout.shoulder_spacing = 0.6
    with pytest.raises(ConfigError) as e:
        dexter_model.add_dexter(MultibodyPlant(0.001), scenario.layout)
    assert e.value.field == "layout.shoulder_spacing"


def test_frame_jacobian_matches_finite_differences(station_plant):
    plant, _, res, _ = station_plant
    context = plant.CreateDefaultContext()
    for name, frame in (("left_arm", "palm"), ("right_hand", "finger2_tip"), ("head", "left_camera")):
        dut = res[name]
        q0 = dut.home + 0.05
        resources.set_positions(plant, context, dut, q0)
        J = resources.frame_jacobian(plant, context, dut, frame)
        assert J.shape == (3, dut.size)
        h = 1e-6
        for k in range(dut.size):
            # set_positions moves coupled followers with their leaders, as
            # the coupler constraints do, so the hand's columns include them.
            dq = np.zeros(dut.size)
            dq[k] = h
            resources.set_positions(plant, context, dut, q0 + dq)
            p_plus = resources.frame_pose(plant, context, dut, frame).translation()
            resources.set_positions(plant, context, dut, q0 - dq)
            p_minus = resources.frame_pose(plant, context, dut, frame).translation()
            np.testing.assert_allclose(J[:, k], (p_plus - p_minus) / (2 * h), atol=1e-6)
        resources.set_positions(plant, context, dut, q0)
    spatial = resources.frame_jacobian(plant, context, res["head"], "left_camera", kind="spatial")
    assert spatial.shape == (6, 4)
    # Each vergence joint moves only its own camera.
    np.testing.assert_array_equal(spatial[:, 3], 0.0)
    right = resources.frame_jacobian(plant, context, res["head"], "right_camera", kind="spatial")
    np.testing.assert_array_equal(right[:, 2], 0.0)
    assert np.linalg.norm(spatial[:, 2]) > 0.5 and np.linalg.norm(right[:, 3]) > 0.5
    with pytest.raises(KeyError):
        resources.frame_jacobian(plant, context, res["head"], "palm")


def test_reference_filter_is_a_smooth_critically_damped_reference():
    home = np.array([0.1, -0.2])
    w, h, step = 10.0, 0.001, np.array([0.05, -0.1])
    A, B, f0, C, D, y0 = resources.reference_filter(home, bandwidth=w, period=h)
    x = np.zeros(4)
    np.testing.assert_allclose(C @ x + D @ home + y0, [0.1, -0.2, 0.0, 0.0], atol=1e-15)
    np.testing.assert_array_equal(D, 0.0)  # no feedthrough
    u = home + step
    peak_v = np.zeros(2)
    for k in range(1, 1501):
        x = A @ x + B @ u + f0
        y = C @ x + y0
        t = k * h
        # Exact samples of q(t) = home + step (1 - (1 + w t) e^{-w t}).
        np.testing.assert_allclose(y[:2], home + step * (1 - (1 + w * t) * math.exp(-w * t)),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(y[2:], step * w * w * t * math.exp(-w * t), rtol=0, atol=1e-12)
        peak_v = np.maximum(peak_v, np.abs(y[2:]))
    np.testing.assert_allclose(y[:2], u, atol=1e-4)
    # The velocity of a step's reference peaks at w * step / e, not a spike.
    np.testing.assert_allclose(peak_v, np.abs(step) * w / math.e, rtol=1e-4)
    with pytest.raises(ValueError):
        resources.reference_filter(home, bandwidth=0.0, period=h)


def test_fingertip_forces_sum_and_sign():
    tips = [10, 11, 12]
    contacts = [
        (3, 10, [0.0, 0.0, 2.0]),      # table (A) pushes fingertip 1 (B) up
        (11, 3, [0.0, 0.0, -1.5]),     # fingertip 2 is body A: it feels +1.5 up
        (10, 4, [1.0, 0.0, 0.0]),      # a second contact on fingertip 1
        (5, 6, [9.0, 9.0, 9.0]),       # not a fingertip
        (3, 12, [np.nan, 0.0, 1.0]),   # a NaN force never leaves the sensor
    ]
    dut = resources.fingertip_forces(contacts, tips)
    np.testing.assert_allclose(dut, [-1.0, 0.0, 2.0, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(resources.fingertip_forces([], tips), np.zeros(9))


def test_vergence_turns_each_camera_inwards_about_its_vertical_axis(station_plant):
    plant, _, res, _ = station_plant
    context = plant.CreateDefaultContext()
    head = res["head"]
    v = resources.NEUTRAL_VERGENCE
    resources.set_positions(plant, context, head, [0.0, 0.0, 0.0, 0.0])
    parallel = {c: resources.frame_pose(plant, context, head, c) for c in ("left_camera", "right_camera")}
    resources.set_positions(plant, context, head, [0.0, 0.0, v, v])
    verged = {c: resources.frame_pose(plant, context, head, c) for c in ("left_camera", "right_camera")}
    for c in verged:
        # The optical centre stays put and the image's vertical axis (+y, down) is the joint axis.
        np.testing.assert_allclose(verged[c].translation(), parallel[c].translation(), atol=1e-12)
        np.testing.assert_allclose(verged[c].rotation().matrix()[:, 1], parallel[c].rotation().matrix()[:, 1],
                                   atol=1e-12)
        z0, z1 = parallel[c].rotation().matrix()[:, 2], verged[c].rotation().matrix()[:, 2]
        assert math.acos(np.clip(z0 @ z1, -1, 1)) == pytest.approx(v, abs=1e-9)
    # Equal positive vergence converges the optical axes: they meet on the midline,
    # NEUTRAL_FIXATION_DISTANCE ahead of the baseline.
    pL, zL = verged["left_camera"].translation(), verged["left_camera"].rotation().matrix()[:, 2]
    pR, zR = verged["right_camera"].translation(), verged["right_camera"].rotation().matrix()[:, 2]
    s = (pR - pL)[1] / (zL - zR)[1]
    meet_l, meet_r = pL + s * zL, pR + s * zR
    np.testing.assert_allclose(meet_l, meet_r, atol=1e-9)
    assert meet_l[1] == pytest.approx(0.5 * (pL + pR)[1], abs=1e-9)
    assert meet_l[0] - pL[0] == pytest.approx(resources.NEUTRAL_FIXATION_DISTANCE, abs=2e-3)


@pytest.mark.parametrize("sampled", [False, True])
def test_contact_results_are_live_unless_sampled_output_ports(sampled):
    """Live (the default): the contact results, hence the load cells, are those of the
    current state, with no step taken; sampled (Drake's default): the last step's."""
    import dataclasses

    from pydrake.systems.framework import DiagramBuilder

    scenario = dataclasses.replace(resolve_scenario("three-objects"), sampled_output_ports=sampled)
    builder = DiagramBuilder()
    plant, _, scene = dexter_model.add_station_plant(builder, scenario)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    assert plant.has_sampled_output_ports() is sampled
    assert (plant_context.num_abstract_states() > 0) is sampled  # live: the state is [q, v] only
    ball = scene.balls[0]
    resting = next(o for o in scenario.objects if o.name == ball).position
    dexter_model.set_object_position(plant, plant_context, ball, np.add(resting, [0.0, 0.0, -0.002]))
    contacts = plant.get_contact_results_output_port().Eval(plant_context).num_point_pair_contacts()
    assert (contacts == 0) is sampled
