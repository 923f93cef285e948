"""Dexter and its scene as a MultibodyPlant, built from a typed Scenario.

Dexter is assembled from separately parsed SDFormat models (models/dexter/):
a torso welded to the world, two WAM arms welded to its sides, a BarrettHand on
each arm's flange and the BiSight head on top. Each arm, hand and the head is
its own model instance, named after its resource (dexter_drake.resources), so
each has its own PD desired-state port and its own state output port.

The layout is a set of estimates (dexter_parameters.md, "E"), so every layout
number comes from `Scenario.layout`: the weld poses are computed here
(`arm_base_pose`, `head_base_pose`) and the two numbers inside the head model
(tilt-axis height, stereo baseline: the eye links' poses) are written into
the head's SDF text
before parsing (`sdf_text`).

Scene objects come from `Scenario.objects`: a "table" is a box welded to the
world (its top face centre at `position`), a "ball" a free sphere body. Each is
its own model instance named after the object. A floor (a half space) gives
free balls somewhere to rest. `set_object_position` and `park_object` move a
ball on a live Context between actions (the scenario director's helpers).

World frame: x forward from the robot, y to its left, z up; metres, kg, rad.
"""

from __future__ import annotations

import dataclasses
import math
import os
import xml.etree.ElementTree as ET
from importlib import resources as importlib_resources
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from dexter_drake.colours import COLOURS, FLOOR_RGBA, ROBOT_RGBA
from dexter_drake.errors import ConfigError
from dexter_drake.resources import (
    HAND_COUPLERS, HANDS, HOME, RESOURCE_NAMES, WAM_SHOULDER_ABOVE_BASE, pd_gains,
    resource_joint_names)

if TYPE_CHECKING:  # pragma: no cover - typing only
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.framework import Context

    from dexter_drake.scenario import Layout, Scenario, SceneObject

# Default table top when a scenario gives no size: [x, y, thickness], m.
DEFAULT_TABLE_SIZE = (0.70, 1.10, 0.04)
DEFAULT_BALL_RADIUS = 0.04
# Coulomb friction of the scene (static, dynamic): rubber-like balls on a table.
FRICTION = (0.9, 0.7)
# Where parked balls wait: on the floor this far behind the torso, m. Behind the
# robot is outside every camera view the head's joint limits allow.
PARK_BEHIND = 1.2
PARK_SPACING = 0.25


def model_path(name: str) -> Path:
    """Path of an SDF file in models/dexter/ ("wam7.sdf", "bh8.sdf", ...)."""
    return Path(str(importlib_resources.files("dexter_drake.models").joinpath("dexter", name)))


def _pose_text(xyz: Sequence[float], rpy: Sequence[float] = (0.0, 0.0, 0.0)) -> str:
    return " ".join(repr(float(v)) for v in (*xyz, *rpy))


def sdf_text(filename: str, model_name: str, poses: dict[str, str] | None = None) -> str:
    """Reads one of Dexter's SDF files, renames its model and overrides poses.

    Args:
        filename: a file in models/dexter/.
        model_name: the name of the model instance to create.
        poses: {element name: pose text}: the `<pose>` of the link or frame with
            that name is replaced (how layout parameters reach the head model).

    Returns:
        SDFormat text for `Parser.AddModelsFromString(text, "sdf")`.
    """
    tree = ET.parse(model_path(filename))
    model = tree.getroot().find("model")
    model.set("name", model_name)
    for name, pose in (poses or {}).items():
        elements = [e for e in model if e.get("name") == name and e.tag in ("link", "frame")]
        if len(elements) != 1:
            raise KeyError(f"{filename}: no unique link or frame named {name!r}")
        pose_el = elements[0].find("pose")
        pose_el.text = pose
    return ET.tostring(tree.getroot(), encoding="unicode")


def make_parser(plant: "MultibodyPlant"):
    """A Drake Parser for `plant` that also works with networking switched off.

    Every Parser registers Drake's remote `drake_models` package, and with
    DRAKE_ALLOW_NETWORK set without "package_map" (the tests set "meshcat")
    that registration itself raises. Registering is not downloading: our
    models use no package:// URLs, so nothing is ever fetched. The variable is
    widened for the constructor only, then restored.
    """
    from pydrake.multibody.parsing import Parser

    allow = os.environ.get("DRAKE_ALLOW_NETWORK")
    tokens = [t for t in (allow or "").split(":") if t and t != "none"]
    if allow is None or "package_map" in tokens:
        return Parser(plant)
    os.environ["DRAKE_ALLOW_NETWORK"] = ":".join([*tokens, "package_map"])
    try:
        return Parser(plant)
    finally:
        os.environ["DRAKE_ALLOW_NETWORK"] = allow


def check_layout(layout: "Layout", file: str = "<scenario>") -> None:
    """Raises ConfigError if the layout cannot be built (arms would overlap)."""
    minimum = 2.0 * WAM_SHOULDER_ABOVE_BASE
    if not layout.shoulder_spacing > minimum:
        raise ConfigError(file, "layout.shoulder_spacing",
                          f"must exceed {minimum:.3f} m (twice the WAM base-to-shoulder "
                          f"distance), got {layout.shoulder_spacing}")
    for key in ("pan_above_shoulders", "tilt_above_pan"):
        if not getattr(layout, key) > 0.0:
            raise ConfigError(file, f"layout.{key}", f"must be > 0, got {getattr(layout, key)}")
    if not layout.shoulder_height > layout.torso_position[2]:
        raise ConfigError(file, "layout.shoulder_height",
                          "must be above the torso's base (layout.torso_position z)")


def arm_base_pose(layout: "Layout", side: str) -> "RigidTransform":
    """X_TB: a WAM base (mounting face) in the torso frame.

    The base's +z points laterally outward (left arm: +y, right arm: -y) and
    its +x points forward, so the shoulder point sits `shoulder_spacing/2` from
    the midline at `shoulder_height`.
    """
    from pydrake.math import RigidTransform, RollPitchYaw

    sign = {"left": 1.0, "right": -1.0}[side]
    y = sign * (0.5 * layout.shoulder_spacing - WAM_SHOULDER_ABOVE_BASE)
    z = layout.shoulder_height - layout.torso_position[2]
    return RigidTransform(RollPitchYaw(-sign * math.pi / 2, 0.0, 0.0), [0.0, y, z])


def head_base_pose(layout: "Layout") -> "RigidTransform":
    """X_TH: the head's pan base in the torso frame (pan axis on the midline)."""
    from pydrake.math import RigidTransform

    z = layout.shoulder_height - layout.torso_position[2] + layout.pan_above_shoulders
    return RigidTransform([0.0, 0.0, z])


def eye_pose_on_tilt(layout: "Layout", side: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(xyz, rpy) of an eye link (vergence joint origin) on the tilt link.

    The camera frame sits at the eye link's origin (Drake camera convention,
    bisight_head.sdf), so at zero vergence the cameras are parallel, half the
    stereo baseline either side of the midline.
    """
    sign = {"left": 1.0, "right": -1.0}[side]
    return (0.04, sign * 0.5 * layout.camera_baseline, 0.0), (0.0, 0.0, 0.0)


def head_pose_overrides(layout: "Layout") -> dict[str, str]:
    """{link name: pose text} written into bisight_head.sdf from the layout."""
    poses = {"tilt_link": _pose_text((0.0, 0.0, layout.tilt_above_pan))}
    poses.update({f"{s}_eye": _pose_text(*eye_pose_on_tilt(layout, s)) for s in ("left", "right")})
    return poses


def add_dexter(plant: "MultibodyPlant", layout: "Layout") -> dict[str, object]:
    """Adds Dexter to an unfinalised plant; returns {instance name: ModelInstanceIndex}.

    Instances: "torso", "left_arm", "right_arm", "left_hand", "right_hand",
    "head". Joint defaults are set to the home posture (resources.HOME), and
    the hands' coupler constraints are added (the plant must use the SAP solver
    family: discrete_contact_approximation "sap", "lagged" or "similar").
    """
    from pydrake.math import RigidTransform

    check_layout(layout)
    parser = make_parser(plant)

    def add(filename: str, name: str, poses: dict[str, str] | None = None):
        (instance,) = parser.AddModelsFromString(sdf_text(filename, name, poses), "sdf")
        return instance

    instances: dict[str, object] = {}
    instances["torso"] = add("torso.sdf", "torso")
    torso = plant.GetFrameByName("torso", instances["torso"])
    plant.WeldFrames(plant.world_frame(), torso, RigidTransform(list(layout.torso_position)))

    for side in ("left", "right"):
        arm = add("wam7.sdf", f"{side}_arm")
        hand = add("bh8.sdf", f"{side}_hand")
        instances[f"{side}_arm"], instances[f"{side}_hand"] = arm, hand
        plant.WeldFrames(torso, plant.GetFrameByName("base", arm), arm_base_pose(layout, side))
        plant.WeldFrames(plant.GetFrameByName("flange", arm), plant.GetFrameByName("palm", hand),
                         RigidTransform())

    instances["head"] = add("bisight_head.sdf", "head", head_pose_overrides(layout))
    plant.WeldFrames(torso, plant.GetFrameByName("head_base", instances["head"]),
                     head_base_pose(layout))

    for name in RESOURCE_NAMES:
        instance = instances[name]
        for joint_name, q in zip(resource_joint_names(name), HOME[name]):
            plant.GetJointByName(joint_name, instance).set_default_angle(q)
    for hand in HANDS:
        home = dict(zip(resource_joint_names(hand), HOME[hand]))
        for follower, leader, ratio, offset in HAND_COUPLERS:
            f = plant.GetJointByName(follower, instances[hand])
            f.set_default_angle(ratio * home[leader] + offset)
            plant.AddCouplerConstraint(joint0=f, joint1=plant.GetJointByName(leader, instances[hand]),
                                       gear_ratio=ratio, offset=offset)
    return instances


def _proximity(friction: tuple[float, float] = FRICTION):
    from pydrake.geometry import ProximityProperties
    from pydrake.multibody.plant import CoulombFriction

    props = ProximityProperties()
    props.AddProperty("material", "coulomb_friction", CoulombFriction(*friction))
    return props


#: The floor's side and the contact box's depth, m.
FLOOR_SIZE = 8.0
FLOOR_DEPTH = 1.0


def add_floor(plant: "MultibodyPlant") -> None:
    """A floor at z = 0: a large box for contact (top face at z = 0), a thin one to look at.

    A box, not a HalfSpace: Drake warns on every build that rigid half spaces take
    no part in deformable contact; the box is as flat where anything lands.
    """
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform

    world = plant.world_body()
    plant.RegisterCollisionGeometry(world, RigidTransform([0.0, 0.0, -FLOOR_DEPTH / 2]),
                                    Box(FLOOR_SIZE, FLOOR_SIZE, FLOOR_DEPTH), "floor", _proximity())
    plant.RegisterVisualGeometry(world, RigidTransform([0.0, 0.0, -0.005]), Box(FLOOR_SIZE, FLOOR_SIZE, 0.01),
                                 "floor", np.array(FLOOR_RGBA))


def add_scene_objects(plant: "MultibodyPlant", objects: Sequence["SceneObject"]) -> dict[str, object]:
    """Adds the scenario's table(s) and balls; returns {object name: ModelInstanceIndex}.

    Each object is a model instance with one body named after the object. A
    table is welded with its top face centre at `position`; grey legs reach the
    floor. A ball is a free solid sphere (`size=[radius]`, `mass`) resting at
    `position` by default. Colours come from dexter_drake.colours.
    """
    from pydrake.geometry import Box, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import QuaternionFloatingJoint, SpatialInertia, UnitInertia

    out: dict[str, object] = {}
    for obj in objects:
        rgba = np.array(COLOURS[obj.colour].rgba)
        instance = plant.AddModelInstance(obj.name)
        out[obj.name] = instance
        p = np.asarray(obj.position, dtype=float)
        if obj.shape == "table":
            lx, ly, lz = obj.size or DEFAULT_TABLE_SIZE
            body = plant.AddRigidBody(obj.name, instance, SpatialInertia.SolidBoxWithMass(
                20.0, lx, ly, lz))
            top = Box(lx, ly, lz)
            X_BG = RigidTransform([0.0, 0.0, -0.5 * lz])
            plant.RegisterVisualGeometry(body, X_BG, top, f"{obj.name}_top", rgba)
            plant.RegisterCollisionGeometry(body, X_BG, top, f"{obj.name}_top", _proximity())
            leg_h = p[2] - lz
            if leg_h > 0.0:
                for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
                    plant.RegisterVisualGeometry(
                        body, RigidTransform([sx * (0.5 * lx - 0.04), sy * (0.5 * ly - 0.04),
                                              -lz - 0.5 * leg_h]),
                        Box(0.04, 0.04, leg_h), f"{obj.name}_leg{i}", np.array(ROBOT_RGBA))
            plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform(p))
        else:
            (radius,) = obj.size or (DEFAULT_BALL_RADIUS,)
            body = plant.AddRigidBody(obj.name, instance, SpatialInertia(
                obj.mass, np.zeros(3), UnitInertia.SolidSphere(radius)))
            plant.RegisterVisualGeometry(body, RigidTransform(), Sphere(radius), obj.name, rgba)
            plant.RegisterCollisionGeometry(body, RigidTransform(), Sphere(radius), obj.name,
                                            _proximity())
            # An explicit floating joint, to carry the ball's rolling resistance.
            joint = plant.AddJoint(QuaternionFloatingJoint(
                f"{obj.name}{FLOATING_SUFFIX}", plant.world_frame(), body.body_frame(),
                angular_damping=rolling_damping(obj.mass, radius)))
            joint.SetDefaultPose(RigidTransform(p))
    return out


#: A ball's floating joint is named after the ball with this suffix.
FLOATING_SUFFIX = "_floating"

#: A ball rolling freely on the table loses its speed with this time constant, s.
#: Drake's point contact has no rolling resistance, so a ball nudged by a
#: fingertip would roll until it fell off the table; a real rubber ball on a
#: table deforms and stops within a few centimetres. 0.2 s stops a ball rolling
#: at 0.1 m/s within 2 cm.
ROLLING_TIME_CONSTANT = 0.2


def rolling_damping(mass: float, radius: float, time_constant: float = ROLLING_TIME_CONSTANT) -> float:
    """Viscous rolling resistance of a ball, N m s (angular damping on its floating joint).

    A ball rolling without slipping turns about its contact point, where its
    inertia is 7/5 m r^2; a torque -d omega then decays omega with time constant
    7/5 m r^2 / d, so d = 7/5 m r^2 / time_constant.
    """
    if not (mass > 0.0 and radius > 0.0 and time_constant > 0.0):
        raise ValueError(f"rolling_damping needs positive mass, radius and time constant, got "
                         f"{mass}, {radius}, {time_constant}")
    return 1.4 * mass * radius * radius / time_constant


def exclude_robot_self_collisions(plant: "MultibodyPlant", scene_graph, robot_instances) -> None:
    """Filters contact among Dexter's own bodies (the arms do not touch each other here).

    Touch is sensed against the world: the table, balls and floor.
    """
    from pydrake.geometry import CollisionFilterDeclaration

    bodies = [plant.get_body(b) for i in robot_instances for b in plant.GetBodyIndices(i)]
    geometry = plant.CollectRegisteredGeometries(bodies)
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(geometry))


@dataclasses.dataclass
class SceneModel:
    """What `add_station_plant` put in the plant.

    Attributes:
        robot: {instance name: ModelInstanceIndex} for Dexter's parts.
        objects: {object name: ModelInstanceIndex} in scenario order.
        balls: names of the free objects, in scenario order.
        park_positions: {ball name: where park_object puts it}, m.
    """

    robot: dict[str, object]
    objects: dict[str, object]
    balls: tuple[str, ...]
    park_positions: dict[str, np.ndarray]


def park_positions(scenario: "Scenario") -> dict[str, np.ndarray]:
    """Resting places behind the robot for each ball, m (out of every camera view)."""
    balls = [o for o in scenario.objects if o.shape == "ball"]
    x0, y0, _ = scenario.layout.torso_position
    out = {}
    for i, obj in enumerate(balls):
        (radius,) = obj.size or (DEFAULT_BALL_RADIUS,)
        y = y0 + (i - 0.5 * (len(balls) - 1)) * PARK_SPACING
        out[obj.name] = np.array([x0 - PARK_BEHIND, y, radius])
    return out


def apply_pd_gains(plant: "MultibodyPlant", robot: dict[str, object]) -> None:
    """Makes every resource's actuators implicit PD motor units (resources.PD_GAINS).

    Must be called before Finalize. The PD law runs inside the discrete plant
    solver, u = clamp(-kp (q - q_d) - kd (v - v_d) + u_ff, -effort, effort),
    with the desired state from the resource's desired-state input port.
    """
    from pydrake.multibody.tree import PdControllerGains

    for name in RESOURCE_NAMES:
        kp, kd = pd_gains(name)
        instance = robot[name]
        for joint_name, p, d in zip(resource_joint_names(name), kp, kd):
            # Drake's SDF parser names each actuator after its joint.
            actuator = plant.GetJointActuatorByName(joint_name, instance)
            actuator.set_controller_gains(PdControllerGains(p=float(p), d=float(d)))


def add_station_plant(builder, scenario: "Scenario", *, with_pd_gains: bool = True):
    """Adds the plant and SceneGraph with Dexter, the floor and the scene objects.

    The plant is discrete at `scenario.time_step` with point contact and the
    SAP-based "lagged" approximation (needed for the hands' coupler
    constraints and the plant's implicit PD motor units); its output ports
    are live unless `scenario.sampled_output_ports` (then its state is only
    the numeric [q, v] and its step a discrete update).

    Args:
        builder: a DiagramBuilder.
        scenario: the validated scenario.
        with_pd_gains: give the actuators PD gains (the motor units' H); without
            them the actuators take raw torques only.

    Returns:
        (plant, scene_graph, SceneModel); the plant is finalised.
    """
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig

    config = MultibodyPlantConfig(time_step=scenario.time_step, contact_model="point",
                                  discrete_contact_approximation="lagged",
                                  use_sampled_output_ports=scenario.sampled_output_ports)
    plant, scene_graph = AddMultibodyPlant(config, builder)
    robot = add_dexter(plant, scenario.layout)
    add_floor(plant)
    objects = add_scene_objects(plant, scenario.objects)
    if with_pd_gains:
        apply_pd_gains(plant, robot)
    plant.Finalize()
    exclude_robot_self_collisions(plant, scene_graph, robot.values())
    balls = tuple(o.name for o in scenario.objects if o.shape == "ball")
    return plant, scene_graph, SceneModel(robot, objects, balls, park_positions(scenario))


def _ball_joint(plant: "MultibodyPlant", name: str):
    """The floating joint of ball `name` (its six degrees of freedom)."""
    try:
        instance = plant.GetModelInstanceByName(name)
    except RuntimeError:
        raise KeyError(f"no scene object named {name!r}") from None
    if not plant.HasJointNamed(f"{name}{FLOATING_SUFFIX}", instance):
        raise ValueError(f"{name!r} is not a free object (a table cannot be moved)")
    return plant.GetJointByName(f"{name}{FLOATING_SUFFIX}", instance)


def set_object_position(plant: "MultibodyPlant", plant_context: "Context", name: str,
                        position: Sequence[float]) -> None:
    """Places a ball at rest with its centre at `position` (m, world), upright.

    For the scenario director between actions: write it into the plant's
    context of a live diagram Context; the next step starts from rest there.
    """
    from pydrake.math import RigidTransform

    p = np.asarray(position, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"position of {name!r} must be 3 finite numbers, got {position!r}")
    joint = _ball_joint(plant, name)
    joint.SetPose(plant_context, RigidTransform(p))
    joint.set_angular_velocity(plant_context, np.zeros(3))
    joint.set_translational_velocity(plant_context, np.zeros(3))


def park_object(plant: "MultibodyPlant", plant_context: "Context", name: str,
                scene: SceneModel) -> None:
    """Puts a ball at rest out of the cameras' view (on the floor behind the robot)."""
    set_object_position(plant, plant_context, name, scene.park_positions[name])


def object_position(plant: "MultibodyPlant", plant_context: "Context", name: str) -> np.ndarray:
    """Ground-truth centre of a scene object, m (tests and the sampled world only)."""
    instance = plant.GetModelInstanceByName(name)
    return plant.GetBodyByName(name, instance).EvalPoseInWorld(plant_context).translation().copy()
