"""The stability analysis's closed loops, built with the control layers' own builders.

Each loop is `add_head_layer` or `add_limb_layer` (diagrams/control.py) with the
scenario's `control:` block, exactly as the schema station and the exploration
diagram call them, closed through the analysis models (systems/analysis_models.py)
instead of the station: `MotorUnitModel` at the layer's period in place of the
reference integrator and the motor units (at offset 0: the layer's offset only
shifts the same difference equation in time, and Drake's `Linearize` accepts a
difference-equation system only without one; the controllers keep theirs), `TargetProjection` in
place of cameras and perception, `SphereContactModel` in place of contact.
Predicates are left out (they are not part of the loop's dynamics, and a
difference-equation loop has one discrete state group); the saccade's target
is fixed (its retargeting is a discrete choice, not a control law).

`closed=False` gives the same controllers open at the joints: input `q`, outputs
`defined` and `phi` of the superior controller and the composite's `delta_tau`,
for the sampled Lyapunov checks (dexter_drake.app.stability).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, Multiplexer, PassThrough

from dexter_drake import perception as P
from dexter_drake.control_config import ArmControl, HeadControl
from dexter_drake.dexter_model import head_pose_overrides, make_parser, sdf_text
from dexter_drake.diagrams.control import HAND_PRESHAPE, TOUCH_POINT, add_head_layer, add_limb_layer
from dexter_drake.resources import ARM_JOINTS, HAND_COUPLERS, HAND_JOINTS, HEAD_JOINTS
from dexter_drake.diagrams.station import camera_models
from dexter_drake.scenario import Layout, Scenario
from dexter_drake.systems.analysis_models import MotorUnitModel, SphereContactModel, TargetProjection
from dexter_drake.systems.motor_units import DEFAULT_REFERENCE_BANDWIDTH as MOTOR_BANDWIDTH

#: The analysis ball in the hand: radius and the fingertip spheres', m.
BALL_RADIUS = 0.04
TIP_RADIUS = 0.0085


def _plant(models: Sequence[tuple[str, str, object]], welds) -> MultibodyPlant:
    """A kinematic MultibodyPlant of Dexter parts: (sdf file, instance name, poses)."""
    plant = MultibodyPlant(0.0)
    parser = make_parser(plant)
    for filename, name, poses in models:
        parser.AddModelsFromString(sdf_text(filename, name, poses), "sdf")
    welds(plant)
    plant.Finalize()
    return plant


def head_plant(layout: Layout) -> MultibodyPlant:
    """The BiSight head (model instance "head") of `layout`, its base 1.5 m above the origin."""
    def weld(plant):
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("head_base"), RigidTransform([0.0, 0.0, 1.5]))

    return _plant([("bisight_head.sdf", "head", head_pose_overrides(layout))], weld)


def arm_hand_plant() -> MultibodyPlant:
    """The right WAM (base at the origin) carrying the right BarrettHand."""
    def weld(plant):
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
        plant.WeldFrames(plant.GetFrameByName("flange"), plant.GetFrameByName("palm"))

    return _plant([("wam7.sdf", "right_arm", None), ("bh8.sdf", "right_hand", None)], weld)


def camera_model(scenario: Scenario) -> P.CameraModel:
    """The pinhole model a scenario's head cameras share (as on its station)."""
    return camera_models(scenario)["left_camera"].pinhole


def set_hand(plant, context, q_hand) -> None:
    """Puts the right hand's joints (and their coupled distal joints) at q_hand, rad."""
    inst = plant.GetModelInstanceByName("right_hand")
    values = dict(zip(HAND_JOINTS, q_hand))
    for name, value in values.items():
        plant.GetJointByName(name, inst).set_angle(context, value)
    for follower, leader, gear, offset in HAND_COUPLERS:
        plant.GetJointByName(follower, inst).set_angle(context, gear * values[leader] + offset)


def set_arm(plant, context, q_arm) -> None:
    inst = plant.GetModelInstanceByName("right_arm")
    for name, value in zip(ARM_JOINTS, q_arm):
        plant.GetJointByName(name, inst).set_angle(context, value)


def grasp_point(plant) -> np.ndarray:
    """The grasp point in the palm-face frame (the `TOUCH_POINT` fingertip at the preshape), m:
    as `diagrams.control.grasp_offset` computes it on the station."""
    context = plant.CreateDefaultContext()
    set_hand(plant, context, HAND_PRESHAPE)
    inst = plant.GetModelInstanceByName("right_hand")
    X_WF = plant.GetFrameByName("palm_face", inst).CalcPoseInWorld(context)
    tip = plant.GetFrameByName(TOUCH_POINT, inst).CalcPoseInWorld(context).translation()
    return np.asarray(X_WF.inverse().multiply(tip), dtype=float)


def _limits(plant, instance: str, joints: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    inst = plant.GetModelInstanceByName(instance)
    lo = np.array([plant.GetJointByName(j, inst).position_lower_limits()[0] for j in joints])
    hi = np.array([plant.GetJointByName(j, inst).position_upper_limits()[0] for j in joints])
    return lo, hi


def _enables(builder, layer, enabled: Sequence[str]) -> None:
    on = builder.AddSystem(ConstantVectorSource([1.0]))
    off = builder.AddSystem(ConstantVectorSource([0.0]))
    for key in layer.controllers:
        layer.connect_enable(builder, key, (on if key in enabled else off).get_output_port())


@dataclasses.dataclass
class HeadLoop:
    """A head loop: the diagram and handles to its parts.

    Attributes:
        diagram: closed: output 0 `blobs` (both images' blob features); open:
            input `q`, outputs `defined`, `phi` (the superior), `delta_tau`.
        head: the HeadLayer (its controllers and composite, as the station runs them).
        motor: the MotorUnitModel (closed loops) or None.
        projection: the TargetProjection.
    """

    diagram: object
    head: object
    motor: object
    projection: object


def head_loop(config: HeadControl, plant, camera: P.CameraModel, target, *,
              enabled: Sequence[str] = ("track", "saccade"), saccade_target=(0.3, -0.4),
              closed: bool = True) -> HeadLoop:
    """The head layer (one track on a target at `target`, m, world; the saccade to a fixed
    `saccade_target`) closed through the motor-unit model, or open at the joints."""
    builder = DiagramBuilder()
    n = len(HEAD_JOINTS)
    if closed:
        motor = builder.AddSystem(MotorUnitModel(n, config.period, MOTOR_BANDWIDTH))
        q = motor.GetOutputPort("position_measured")
    else:
        motor = None
        q = builder.AddSystem(PassThrough(n)).get_output_port()
    head = add_head_layer(builder, config, plant=plant, camera=camera, track_keys=["track"], position=q,
                          predicates=False, saccade_target=saccade_target, colour="target")
    proj = builder.AddSystem(TargetProjection(camera, target))
    for side in ("left", "right"):
        builder.Connect(head.kinematics.GetOutputPort(f"{side}_camera_pose"), proj.GetInputPort(f"{side}_camera_pose"))
    head.connect_track_sigma(builder, "track", proj.GetOutputPort("left_blob"), proj.GetOutputPort("right_blob"),
                             proj.GetOutputPort("stereo"))
    _enables(builder, head, enabled)
    superior = head.controllers["track" if "track" in enabled else "saccade"]
    if closed:
        builder.Connect(head.composite.GetOutputPort("delta_tau"), motor.GetInputPort("delta_tau"))
        blobs = builder.AddSystem(Multiplexer([P.BLOB_SIZE, P.BLOB_SIZE]))
        builder.Connect(proj.GetOutputPort("left_blob"), blobs.get_input_port(0))
        builder.Connect(proj.GetOutputPort("right_blob"), blobs.get_input_port(1))
        builder.ExportOutput(blobs.get_output_port(), "blobs")
        builder.ExportOutput(q, "q")
    else:
        _export_open(builder, q.get_system(), superior, head.composite)
    return HeadLoop(builder.Build(), head, motor, proj)


def _export_open(builder, q_sink, superior, composite) -> None:
    builder.ExportInput(q_sink.get_input_port(0), "q")
    builder.ExportOutput(superior.GetOutputPort("defined"), "defined")
    builder.ExportOutput(superior.GetOutputPort("phi"), "phi")
    builder.ExportOutput(composite.GetOutputPort("delta_tau"), "delta_tau")


@dataclasses.dataclass
class LimbLoop:
    """A limb loop (right arm and hand, q = [arm (7), hand (4)]).

    Attributes:
        diagram: closed: outputs `grasp_pose`, `forces`; open: input `q`,
            outputs `defined`, `phi` (the superior), `delta_tau`, `forces`.
        limb: the LimbLayer (its controllers and composite, as the station runs them).
        motor: the MotorUnitModel (closed loops) or None.
        contact: the SphereContactModel.
    """

    diagram: object
    limb: object
    motor: object
    contact: object


def limb_loop(config: ArmControl, plant, reach_target, ball_centre, *,
              enabled: Sequence[str] = ("reach", "touch"), closed: bool = True) -> LimbLoop:
    """The limb layer (reach to `reach_target`, touch on a compliant ball at `ball_centre`;
    m, world) closed through the motor-unit model, or open at the joints.

    The model's servos are ideal (the MotorUnitModel puts q where its filter
    says), so the touch law is told so too (no servo stiffness): the ratio of
    the true to the estimated contact stiffness, which scales the loop gain,
    is 1 here as on the robot, where both include the soft finger servos.
    """
    builder = DiagramBuilder()
    na, nh = len(ARM_JOINTS), len(HAND_JOINTS)
    if closed:
        motor = builder.AddSystem(MotorUnitModel(na + nh, config.period, MOTOR_BANDWIDTH))
        q = motor.GetOutputPort("position_measured")
    else:
        motor = None
        q = builder.AddSystem(PassThrough(na + nh)).get_output_port()
    split = builder.AddSystem(Demultiplexer([na, nh]))
    builder.Connect(q, split.get_input_port())
    contact = builder.AddSystem(SphereContactModel(3, ball_centre, BALL_RADIUS, TIP_RADIUS, config.contact_stiffness))
    hand_lo, hand_hi = _limits(plant, "right_hand", HAND_JOINTS)
    limb = add_limb_layer(builder, config, plant=plant, side="right", reach_keys=["reach"],
                          arm_position=split.get_output_port(0), hand_position=split.get_output_port(1),
                          fingertip_forces=contact.get_output_port(), grasp=grasp_point(plant),
                          closed=tuple(float(v) for v in hand_hi[1:4]), hand_servo_stiffness=None,
                          arm_servo_stiffness=None, predicates=False, approach=False, colour="target")
    for i in (1, 2, 3):
        builder.Connect(limb.hand_kinematics.GetOutputPort(f"tip{i}_pose"), contact.GetInputPort(f"tip{i}_pose"))
    stereo = np.zeros(P.STEREO_SIZE)
    stereo[P.STEREO_FOUND], stereo[P.STEREO_X] = 1.0, reach_target
    limb.connect_reach_sigma(builder, "reach", builder.AddSystem(ConstantVectorSource(stereo)).get_output_port())
    _enables(builder, limb, enabled)
    superior = limb.controllers["touch" if "touch" in enabled else "reach"]
    if closed:
        builder.Connect(limb.composite.GetOutputPort("delta_tau"), motor.GetInputPort("delta_tau"))
        builder.ExportOutput(limb.arm_kinematics.GetOutputPort("grasp_pose"), "grasp_pose")
    else:
        _export_open(builder, q.get_system(), superior, limb.composite)
    builder.ExportOutput(contact.get_output_port(), "forces")
    return LimbLoop(builder.Build(), limb, motor, contact)
