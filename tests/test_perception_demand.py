"""Perception only when its output is used (issue 14): the demand rule, the gated
StereoPerception, the robot world's `perception_active` and the on-demand colour camera."""

import numpy as np
import pytest

from dexter_drake import perception as P
from dexter_drake.colours import COLOURS
from dexter_drake.robot_world import Phase, perception_needed

from test_perception import CAMERA, _camera_poses, _render


@pytest.mark.parametrize("phase, latched, needed", [
    (Phase.SETTLE, False, True), (Phase.IDLE, False, True), (Phase.RUNNING, False, True),
    (Phase.RUNNING, True, False), (Phase.NOOP, False, False), (Phase.SCENE, False, False)])
def test_perception_is_needed_where_its_output_is_read(phase, latched, needed):
    assert perception_needed(phase, latched) is needed


@pytest.mark.parametrize("in_phase, needed", [(0.0, False), (0.0999, False), (0.1, True), (0.25, True)])
def test_the_settle_begins_with_a_gap_in_which_perception_does_not_look(in_phase, needed):
    assert perception_needed(Phase.SETTLE, False, in_phase, gap=0.1) is needed
    assert perception_needed(Phase.IDLE, False, in_phase, gap=0.1)  # the gap is the settle's only


def test_the_settle_implied_by_the_cameras_has_a_reset_and_two_frames():
    """The gap holds one of perception's 10 Hz updates wherever the settle starts, and the
    rest of the settle at least two more (a sample and a velocity)."""
    import dataclasses

    from dexter_drake.robot_world import WorldParams
    from dexter_drake.scenario import Cameras

    p = WorldParams.for_cameras(Cameras())
    assert (p.perception_gap, p.settle) == pytest.approx((0.1, 0.3))
    for start in np.arange(0.0, 0.2, 0.04):  # the world's ticks
        updates = np.arange(0.0, 1.0, 0.1)
        in_settle = updates[(updates >= start - 1e-9) & (updates < start + p.settle - 1e-9)]
        looking = [perception_needed(Phase.SETTLE, False, float(u - start), p.perception_gap) for u in in_settle]
        assert not looking[0] and sum(looking) >= 2
    before = WorldParams.for_cameras(dataclasses.replace(Cameras(), settle_frames=5, settle_gap_frames=0))
    assert (before.perception_gap, before.settle) == (0.0, 0.5)  # the seventh session's


def _gated_perception_with_a_ball(centre):
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.systems.sensors import ImageRgba8U

    from dexter_drake.control_laws import pose_vector
    from dexter_drake.systems.perception import StereoPerception

    dut = StereoPerception([COLOURS["red"]], CAMERA, 0.1, gated=True)
    context = dut.CreateDefaultContext()
    images = {}
    for side, X in zip(("left", "right"), _camera_poses()):
        images[side] = ImageRgba8U(CAMERA.width, CAMERA.height)
        images[side].mutable_data[:] = _render(X, centre, 0.04)
        dut.GetInputPort(f"{side}_camera_pose").FixValue(
            context, pose_vector(RigidTransform(RotationMatrix(X[:3, :3]), X[:3, 3])))
    return dut, context, images


def test_gated_perception_reads_no_image_holds_its_features_and_resets_its_velocity():
    X_WL = _camera_poses()[0]
    centre = X_WL[:3, 3] + X_WL[:3, :3] @ np.array([0.05, 0.02, 1.0])
    dut, context, images = _gated_perception_with_a_ball(centre)
    active = dut.GetInputPort("active")
    for side in ("left", "right"):
        dut.GetInputPort(f"{side}_image").FixValue(context, images[side])
    active.FixValue(context, [1.0])
    for _ in range(2):  # two frames: the velocity filter has a previous sample
        context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    seen = np.array(dut.GetOutputPort("red_stereo").Eval(context))
    assert seen[P.STEREO_FOUND] == 1.0 and np.linalg.norm(seen[P.STEREO_X] - centre) < 0.01
    filters = np.array(context.get_discrete_state(1).get_value())
    assert filters.any()

    # Inactive: the images are replaced by blank ones, and none is read.
    from pydrake.systems.sensors import ImageRgba8U
    for side in ("left", "right"):
        dut.GetInputPort(f"{side}_image").FixValue(context, ImageRgba8U(CAMERA.width, CAMERA.height))
    active.FixValue(context, [0.0])
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    np.testing.assert_array_equal(dut.GetOutputPort("red_stereo").Eval(context), seen)
    assert not np.array(context.get_discrete_state(1).get_value()).any()

    # Active again: it reads the (blank) images.
    active.FixValue(context, [1.0])
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    assert dut.GetOutputPort("red_stereo").Eval(context)[P.STEREO_FOUND] == 0.0


def test_robot_world_asks_for_perception_by_its_phase_and_any_latch():
    from dexter_drake.robot_world import Behaviours, WorldState, initial_state
    from dexter_drake.systems.robot_world import RobotWorld

    import dataclasses

    dut = RobotWorld(Behaviours(("REACHTOUCH(red)",)), latches=2)
    context = dut.CreateDefaultContext()
    out = dut.GetOutputPort("perception_active")

    def at(phase):
        state = dataclasses.replace(initial_state(dut.behaviours), phase=phase)
        context.get_mutable_abstract_state(0).set_value(state)

    at(Phase.RUNNING)
    assert out.Eval(context)[0] == 1.0  # unconnected latches: not latched
    dut.GetInputPort("latched_0").FixValue(context, [0.0])
    dut.GetInputPort("latched_1").FixValue(context, [1.0])
    assert out.Eval(context)[0] == 0.0
    at(Phase.SETTLE)  # entered at t = 0: the gap first, then perception looks
    assert out.Eval(context)[0] == 0.0
    context.SetTime(dut.params.perception_gap)
    assert out.Eval(context)[0] == 1.0
    at(Phase.NOOP)
    dut.GetInputPort("latched_1").FixValue(context, [0.0])
    assert out.Eval(context)[0] == 0.0
    assert isinstance(context.get_abstract_state(0).get_value(), WorldState)


def test_approach_reference_reports_its_latch():
    from dexter_drake.systems.schema_policy import ApproachReference

    dut = ApproachReference(latch=0.06)
    context = dut.CreateDefaultContext()
    stereo = np.zeros(P.STEREO_SIZE)
    stereo[P.STEREO_FOUND], stereo[P.STEREO_X] = 1.0, [0.5, 0.2, 0.79]
    dut.GetInputPort("stereo").FixValue(context, stereo)
    dut.GetInputPort("enable").FixValue(context, [1.0])
    palm = np.zeros(12)
    palm[:3] = [0.3, 0.2, 1.0]  # 0.2 m away: not latched
    dut.GetInputPort("palm_pose").FixValue(context, palm)
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    assert dut.GetOutputPort("latched").Eval(context)[0] == 0.0
    palm[:3] = [0.48, 0.2, 0.9]  # 2 cm: latched
    dut.GetInputPort("palm_pose").FixValue(context, palm)
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    assert dut.GetOutputPort("latched").Eval(context)[0] == 1.0
    dut.GetInputPort("enable").FixValue(context, [0.0])
    context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(context))
    assert dut.GetOutputPort("latched").Eval(context)[0] == 0.0


def test_station_colour_on_demand_renders_the_image_the_sampled_camera_holds():
    """At rest, the colour image rendered when read has the pixels the zero-order hold
    samples at t = 0 (and the sampling hold is there only when asked for)."""
    from pydrake.systems.analysis import Simulator

    from dexter_drake.diagrams.station import make_station
    from dexter_drake.scenario import resolve_scenario

    scenario = resolve_scenario("three-objects")
    images = []
    for sample in (True, False):
        station = make_station(scenario, sample_colour=sample)
        names = {s.get_name() for s in station.diagram.GetSubsystemByName("left_camera").GetSystems()}
        assert ("rgb_sample" in names) is sample
        simulator = Simulator(station.diagram)
        station.hold(simulator.get_mutable_context())
        if sample:  # the hold's sample at t = 0, of the initial poses
            simulator.Initialize()
            simulator.AdvanceTo(1e-3)
        port = station.diagram.GetOutputPort("left_camera.rgb_image")
        images.append(np.array(port.Eval(simulator.get_context()).data))  # on demand: the initial poses
    assert images[0].shape == (240, 320, 4) and images[0].any()
    np.testing.assert_array_equal(images[0], images[1])
