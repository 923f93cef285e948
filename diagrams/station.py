"""The Dexter station: plant, motor units, head cameras and sensors as one Diagram.

`make_station(scenario, meshcat)` builds, from a typed Scenario:

* the MultibodyPlant (Dexter, floor, table, balls) and SceneGraph
  (dexter_drake.dexter_model);
* the low-level motor units (systems.motor_units: the paper's H and G);
* two RgbdSensors on the head's camera frames, rendered by RenderEngineVtk
  headless at `scenario.cameras.rate`;
* fingertip load cells (systems.contact_sensing) and the ground-truth object
  poses (systems.ground_truth; tests and the sampled world only);
* optionally Meshcat visualisation (and contact arrows).

Exported ports (names are the station's interface; keep them):

    inputs   {r}.position                      r in left_arm, right_arm, left_hand,
                                               right_hand, head (rad)
    outputs  {r}.position_measured, {r}.velocity_estimated, {r}.state_estimated
             left_camera.rgb_image, left_camera.depth_image, left_camera.pose
             right_camera.rgb_image, right_camera.depth_image, right_camera.pose
             left_hand.fingertip_forces, right_hand.fingertip_forces  (9-vectors, N)
             contact_results, plant_state, query_object, object_poses

Without motor units (benchmark case (a)) the inputs are `actuation` (raw
torques for all actuators, N m) instead of `{r}.position`.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Mapping, Sequence

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera, MakeRenderEngineVtk,
                              MeshcatVisualizer, MeshcatVisualizerParams, RenderCameraCore, RenderEngineVtkParams,
                              SceneGraph)
from pydrake.math import RigidTransform
from pydrake.multibody.meshcat import ContactVisualizer
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context, Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, MatrixGain, ZeroOrderHold
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, ImageRgba8U, RgbdSensor

from dexter_drake import perception as P
from dexter_drake.dexter_model import SceneModel, add_station_plant, set_object_position
from dexter_drake.resources import (
    FINGERTIP_BODIES, HANDS, Resource, full_posture, make_resources, set_positions)
from dexter_drake.scenario import Scenario
from dexter_drake.systems.camera_scene import add_camera_scene
from dexter_drake.systems.contact_sensing import FingertipForceSensor
from dexter_drake.systems.ground_truth import ObjectPoses
from dexter_drake.systems.motor_units import DEFAULT_REFERENCE_BANDWIDTH, MotorUnits

CAMERA_NAMES = ("left_camera", "right_camera")
RENDERER = "dexter_vtk"


@dataclasses.dataclass(frozen=True)
class StationCamera:
    """One head camera of the station: where it is, its pinhole model, range and rate.

    The intrinsics are `pinhole`'s (`dexter_drake.perception.CameraModel`, the one
    camera model perception, track and the analysis use); the camera frame C has
    +z along the optical axis, +x right and +y down in the image (Drake's convention).

    Attributes:
        name: "left_camera" or "right_camera" (the station's port prefix).
        frame: the plant frame name of the camera on the head model.
        pinhole: image size, field of view, focal length and principal point.
        near, far: clipping range (and depth range), m.
        rate: image rate, Hz.
    """

    name: str
    frame: str
    pinhole: P.CameraModel
    near: float
    far: float
    rate: float

    @property
    def width(self) -> int:
        return self.pinhole.width

    @property
    def height(self) -> int:
        return self.pinhole.height

    @property
    def fov_y(self) -> float:
        return self.pinhole.fov_y

    @property
    def fx(self) -> float:
        return self.pinhole.focal

    @property
    def fy(self) -> float:
        return self.pinhole.focal

    @property
    def cx(self) -> float:
        return float(self.pinhole.principal_point[0])

    @property
    def cy(self) -> float:
        return float(self.pinhole.principal_point[1])

    @property
    def K(self) -> np.ndarray:
        """The 3 x 3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclasses.dataclass
class StationInfo:
    """What a consumer of the station needs to know besides its ports.

    Attributes:
        scenario: the scenario the station was built from.
        resources: Dexter's motor resources (joints, indices, limits, frames).
        cameras: {"left_camera": StationCamera, "right_camera": StationCamera}
            (empty when built without cameras).
        object_names: the scene objects, in `object_poses` order.
        ball_names: the free objects among them.
        scene: the plant's model instances and park positions.
        time_step: the plant's step, s.
        motor_units: whether the motor units are in the diagram.
    """

    scenario: Scenario
    resources: dict[str, Resource]
    cameras: dict[str, StationCamera]
    object_names: tuple[str, ...]
    ball_names: tuple[str, ...]
    scene: SceneModel
    time_step: float
    motor_units: bool


@dataclasses.dataclass
class Station:
    """The built station: the Diagram, handles to its plant, and its info.

    Attributes:
        diagram: the Diagram (ports as in this module's docstring).
        plant: its MultibodyPlant.
        scene_graph: its SceneGraph.
        info: StationInfo.
        motor_units: its MotorUnits (None without motor units).
    """

    diagram: "Diagram"
    plant: "MultibodyPlant"
    scene_graph: "SceneGraph"
    info: StationInfo
    motor_units: object = None

    def plant_context(self, context: "Context") -> "Context":
        """The plant's (mutable) subcontext of a station context."""
        return self.plant.GetMyMutableContextFromRoot(context)

    def hold(self, context: "Context", positions: Mapping[str, Sequence[float]] | None = None) -> None:
        """Fixes every `{r}.position` input (default: the home posture).

        Without motor units, fixes `actuation` to zero instead.
        """
        if not self.info.motor_units:
            self.diagram.GetInputPort("actuation").FixValue(
                context, np.zeros(self.plant.num_actuators()))
            return
        positions = positions or {}
        for name, res in self.info.resources.items():
            q = full_posture(name, positions.get(name, res.home))
            self.diagram.GetInputPort(f"{name}.position").FixValue(context, q)

    def set_positions(self, context: "Context", resource: str, q: Sequence[float]) -> None:
        """Puts a resource at q (rad) at rest, and its motor unit's reference with it.

        For the head, q may be (pan, tilt): the vergence is then neutral.
        """
        res = self.info.resources[resource]
        q = full_posture(resource, q)
        set_positions(self.plant, self.plant_context(context), res, q)
        if self.motor_units is not None:
            sub = self.motor_units.GetMyMutableContextFromRoot(context)
            self.motor_units.set_reference(sub, res, q)

    def set_object_position(self, context: "Context", name: str, position: Sequence[float]) -> None:
        """Places a ball at rest at `position` (m, world)."""
        set_object_position(self.plant, self.plant_context(context), name, position)

    def park_object(self, context: "Context", name: str) -> None:
        """Puts a ball at rest out of the cameras' view."""
        self.set_object_position(context, name, self.info.scene.park_positions[name])


def camera_models(scenario: Scenario) -> dict[str, StationCamera]:
    """The two head cameras of a scenario (no Drake needed)."""
    cam = scenario.cameras
    pinhole = P.CameraModel(cam.width, cam.height, cam.fov_y)
    return {name: StationCamera(name=name, frame=name, pinhole=pinhole, near=cam.near, far=cam.far, rate=cam.rate)
            for name in CAMERA_NAMES}


def _camera_unit(name: str, model: StationCamera, parent_id, X_PB, sample_depth: bool = True,
                 sample_colour: bool = True):
    """One head camera as a small Diagram: an RgbdSensor whose colour (with
    `sample_colour`) and depth (with `sample_depth`) images are sampled by
    zero-order holds at the camera rate; an image not sampled is rendered when read.

    (Drake's RgbdSensorDiscrete also samples a 16-bit depth image, a third
    render per frame that nobody here reads; docs/robot_model.md.)
    """
    info = CameraInfo(width=model.width, height=model.height, fov_y=model.fov_y)
    core = RenderCameraCore(RENDERER, info, ClippingRange(model.near, model.far), RigidTransform())
    builder = DiagramBuilder()
    sensor = builder.AddNamedSystem("rgbd_sensor", RgbdSensor(
        parent_id, X_PB, ColorRenderCamera(core, False),
        DepthRenderCamera(core, DepthRange(model.near, model.far))))
    builder.ExportInput(sensor.query_object_input_port(), "query_object")

    def export(port, name: str, sample: bool, image) -> None:
        if sample:  # held between samples at the camera rate
            hold = builder.AddNamedSystem(f"{name.split('_')[0]}_sample", ZeroOrderHold(
                1.0 / model.rate, AbstractValue.Make(image(model.width, model.height))))
            builder.Connect(port, hold.get_input_port())
            port = hold.get_output_port()
        builder.ExportOutput(port, name)

    export(sensor.color_image_output_port(), "rgb_image", sample_colour, ImageRgba8U)
    export(sensor.depth_image_32F_output_port(), "depth_image", sample_depth, ImageDepth32F)
    builder.ExportOutput(sensor.body_pose_in_world_output_port(), "pose")
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram


def _add_cameras(builder, plant, scene_graph, scenario: Scenario,
                 sample_colour: bool = True) -> dict[str, StationCamera]:
    # Mesa's software rasteriser (llvmpipe) otherwise starts a thread per core;
    # for 320 x 240 images one thread is as fast and leaves the cores to the
    # simulation (and to parallel trials). An explicit setting wins.
    os.environ.setdefault("LP_NUM_THREADS", "1")
    camera_scene, body_frames = add_camera_scene(
        builder, plant, scene_graph, RENDERER, MakeRenderEngineVtk(RenderEngineVtkParams()))
    models = camera_models(scenario)
    head = plant.GetModelInstanceByName("head")
    for name, model in models.items():
        frame = plant.GetFrameByName(model.frame, head)
        unit = builder.AddSystem(_camera_unit(
            name, model, body_frames[int(frame.body().index())], frame.GetFixedPoseInBodyFrame(),
            sample_depth=scenario.cameras.sample_depth, sample_colour=sample_colour))
        builder.Connect(camera_scene.get_query_output_port(), unit.GetInputPort("query_object"))
        for port in ("rgb_image", "depth_image", "pose"):
            builder.ExportOutput(unit.GetOutputPort(port), f"{name}.{port}")
    return models


def front_camera(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """(camera, target) positions, m, world: Meshcat's default view of a station.

    From in front of the table, looking back at the robot, a little above the
    shoulders: both WAMs, both hands, the stereo head, the table and every ball
    are in view and apart (seen from the side the two arms overlap).
    """
    layout = scenario.layout
    torso = np.asarray(layout.torso_position, dtype=float)
    tables = [np.asarray(o.position, dtype=float) for o in scenario.objects if o.shape == "table"]
    table = tables[0] if tables else torso + [0.6, 0.0, 0.75]
    target = np.array([0.5 * (torso[0] + table[0]), torso[1], 0.5 * (table[2] + layout.shoulder_height)])
    ahead = table[0] - torso[0] if table[0] != torso[0] else 0.6
    camera = target + np.array([1.6 * ahead + 0.9, 0.3, 0.45])
    return camera, target


def frame_from_front(meshcat, scenario: Scenario) -> None:
    """Points Meshcat's camera at the station from the front (`front_camera`); live views
    and recordings (`StaticHtml`) open there."""
    camera, target = front_camera(scenario)
    meshcat.SetCameraPose(camera, target)


def make_station(scenario: Scenario, meshcat=None, *, motor_units: bool = True,
                 cameras: bool = True, contact_visualizer: bool = False,
                 reference_bandwidth: float | None = None, sample_colour: bool = True) -> Station:
    """Builds the Dexter station Diagram for a scenario.

    Args:
        scenario: a validated Scenario (dexter_drake.scenario).
        meshcat: a pydrake Meshcat to draw into, or None.
        motor_units: add the motor units (H: implicit PD with filtered desired
            state; G: gravity compensation); without them the plant takes raw
            torques on an `actuation` input.
        cameras: add the two head RgbdSensors (rendered at scenario.cameras.rate).
        contact_visualizer: with `meshcat`, also draw contact forces.
        reference_bandwidth: the motor units' reference filter bandwidth,
            rad/s (default systems.motor_units.DEFAULT_REFERENCE_BANDWIDTH).
        sample_colour: sample the colour images at the camera rate (false:
            `{c}.rgb_image` renders when read, for a consumer that reads it
            only when it needs it).

    Returns:
        A Station (diagram, plant, scene_graph, info).
    """
    builder = DiagramBuilder()
    plant, scene_graph, scene = add_station_plant(builder, scenario, with_pd_gains=motor_units)
    plant.set_name("plant")
    resources = make_resources(plant)
    nx = plant.num_multibody_states()

    if motor_units:
        units = builder.AddSystem(MotorUnits(
            plant, resources, period=scenario.time_step,
            bandwidth=reference_bandwidth or DEFAULT_REFERENCE_BANDWIDTH))
        builder.Connect(plant.get_state_output_port(), units.GetInputPort("plant_state"))
        builder.Connect(units.GetOutputPort("actuation"), plant.get_actuation_input_port())
        for name, res in resources.items():
            builder.ExportInput(units.GetInputPort(f"{name}.position"), f"{name}.position")
            builder.Connect(units.GetOutputPort(f"{name}.desired_state"),
                            plant.get_desired_state_input_port(res.model_instance))
    else:
        builder.ExportInput(plant.get_actuation_input_port(), "actuation")

    for name, res in resources.items():
        select = np.zeros((2 * res.size, nx))
        select[np.arange(2 * res.size), res.state_indices] = 1.0
        state = builder.AddNamedSystem(f"{name}_state", MatrixGain(select))
        split = builder.AddNamedSystem(f"{name}_split", Demultiplexer([res.size, res.size]))
        builder.Connect(plant.get_state_output_port(), state.get_input_port())
        builder.Connect(state.get_output_port(), split.get_input_port())
        builder.ExportOutput(state.get_output_port(), f"{name}.state_estimated")
        builder.ExportOutput(split.get_output_port(0), f"{name}.position_measured")
        builder.ExportOutput(split.get_output_port(1), f"{name}.velocity_estimated")

    for hand in HANDS:
        instance = resources[hand].model_instance
        tips = [plant.GetBodyByName(b, instance).index() for b in FINGERTIP_BODIES]
        sensor = builder.AddNamedSystem(f"{hand}_load_cells", FingertipForceSensor(tips))
        builder.Connect(plant.get_contact_results_output_port(), sensor.get_input_port())
        builder.ExportOutput(sensor.get_output_port(), f"{hand}.fingertip_forces")

    object_names = tuple(o.name for o in scenario.objects)
    truth = builder.AddNamedSystem("ground_truth", ObjectPoses(
        [plant.GetBodyByName(n, scene.objects[n]).index() for n in object_names]))
    builder.Connect(plant.get_body_poses_output_port(), truth.get_input_port())
    builder.ExportOutput(truth.get_output_port(), "object_poses")

    models = _add_cameras(builder, plant, scene_graph, scenario, sample_colour) if cameras else {}

    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, MeshcatVisualizerParams())
        frame_from_front(meshcat, scenario)
        if contact_visualizer:
            ContactVisualizer.AddToBuilder(builder, plant, meshcat)

    diagram = builder.Build()
    diagram.set_name("station")
    info = StationInfo(scenario=scenario, resources=resources, cameras=models,
                       object_names=object_names, ball_names=scene.balls, scene=scene,
                       time_step=scenario.time_step, motor_units=motor_units)
    return Station(diagram=diagram, plant=plant, scene_graph=scene_graph, info=info,
                   motor_units=units if motor_units else None)
