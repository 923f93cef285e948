"""Surface perception from depth on the rendered station: the table top's 3-D point from the
depth at its blob centroids; a ball (compact blob) keeps its stereo triangulation."""

from __future__ import annotations

import numpy as np
import pytest

from dexter_drake import perception as P
from dexter_drake.scenario import resolve_scenario

pytestmark = [pytest.mark.physics, pytest.mark.render]


def _perceive(station, context, dut, dut_context, head_q):
    """Puts the head at `head_q`, renders both cameras and runs one perception update."""
    from dexter_drake.control_laws import pose_vector

    station.set_positions(context, "head", head_q)
    plant_context = station.plant_context(context)
    head = station.info.resources["head"]
    for side in ("left", "right"):
        sensor = station.diagram.GetSubsystemByName(f"{side}_camera").GetSubsystemByName("rgbd_sensor")
        sub = sensor.GetMyContextFromRoot(context)
        dut.GetInputPort(f"{side}_image").FixValue(dut_context, sensor.color_image_output_port().Eval(sub))
        dut.GetInputPort(f"{side}_depth").FixValue(dut_context, sensor.depth_image_32F_output_port().Eval(sub))
        X = station.plant.GetFrameByName(f"{side}_camera", head.model_instance).CalcPoseInWorld(plant_context)
        dut.GetInputPort(f"{side}_camera_pose").FixValue(dut_context, pose_vector(X))
    dut_context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(dut_context))


def _setup(name, colours):
    from dexter_drake.colours import colour
    from dexter_drake.diagrams.station import make_station
    from dexter_drake.systems.perception import StereoPerception

    station = make_station(resolve_scenario(name))
    context = station.diagram.CreateDefaultContext()
    station.hold(context)
    cam = station.info.cameras["left_camera"]
    dut = StereoPerception([colour(c) for c in colours], cam.pinhole, 0.1)
    return station, context, dut, dut.CreateDefaultContext()


def test_table_point_from_depth_lies_on_the_table_top_from_several_head_poses():
    from dexter_drake.director import table_top

    station, context, dut, dut_context = _setup("table", ["green"])
    top = table_top(station.info.scenario)
    seen = 0
    for pan, tilt in ((0.0, -0.75), (0.0, -0.5), (0.25, -0.6), (-0.25, -0.6), (0.2, -0.4)):
        _perceive(station, context, dut, dut_context, (pan, tilt))
        left = dut.GetOutputPort("green_left_blob").Eval(dut_context)
        stereo = dut.GetOutputPort("green_stereo").Eval(dut_context)
        assert left[P.BLOB_FOUND] == 1.0 and stereo[P.STEREO_FOUND] == 1.0, (pan, tilt)
        x = stereo[P.STEREO_X]
        assert abs(x[2] - top.height) < 0.01, (pan, tilt, x)
        assert np.all(np.abs(x[:2] - np.asarray(top.centre)) <= np.asarray(top.half_size)), (pan, tilt, x)
        seen += 1
    assert seen == 5


def test_ball_keeps_its_stereo_triangulation():
    """A compact blob's stereo point lies near the true ball centre, whether or not depth is wired."""
    station, context, dut, dut_context = _setup("three-objects", ["red", "yellow", "blue"])
    head = station.info.resources["head"]
    _perceive(station, context, dut, dut_context, head.home[:2])
    truth = np.asarray(station.diagram.GetOutputPort("object_poses").Eval(context)).reshape(-1, 7)
    names = station.info.object_names
    checked = 0
    for c, name in (("red", "red_ball"), ("yellow", "yellow_ball"), ("blue", "blue_ball")):
        if name not in names:
            continue
        stereo = dut.GetOutputPort(f"{c}_stereo").Eval(dut_context)
        if stereo[P.STEREO_FOUND] < 0.5:
            continue
        # The system's stereo output (not a recomputation of it) against the true position.
        assert np.linalg.norm(stereo[P.STEREO_X] - truth[names.index(name), :3]) < 0.03
        checked += 1
    assert checked >= 2
