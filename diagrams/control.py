"""The control basis's layers as builders: one for the head, one for a limb.

Every diagram that runs the control basis calls these two builders with the
scenario's `control:` block (`dexter_drake.control_config`): the schema
station (diagrams/schema.py), the exploration diagram (diagrams/exploration.py),
the controlled station below and the stability loops (diagrams/stability_loops.py).
So a rate or gain changed in the scenario reaches all of them, and
`dexter-drake stability` analyses the loops the experiments run.

`add_head_layer(builder, config.head, ...)` adds the head's kinematics (camera
frames), `track` per key, `saccade`, the composite tracks ◁ ... ◁ saccade
(SEARCHTRACK = saccade ◁ track), a predicate evaluator per controller and the
head's reference integrator. `add_limb_layer(builder, config.arm, ...)` adds one
side's arm and hand kinematics (the grasp point; the fingertips, carried by the
arm), `reach` per key behind REACHTOUCH's approach reference, `touch`, the
composite touch ◁ reach (REACHTOUCH = reach ◁ touch), predicates, and the
arm's and hand's reference integrators (which clamp to the joint limits).
Both return handles; the caller connects sigma and the `enable` inputs
(`connect_enable`). Without a station (`command=None`, `predicates=False`)
the same controllers and composite close a loop through an analysis model.

`make_controlled_station(scenario)` builds the station with perception and
both layers (the right limb) and exports, per controller key k ("track.red",
"reach.red", "saccade", "touch"): input `k.enable`; outputs `k.predicate`,
`k.phi`, `k.phi_dot`, `k.defined`; plus `perception.<c>.left_blob|right_blob|stereo`,
`{r}.reference` and every station output under its own name.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer

from dexter_drake import perception as P
from dexter_drake.colours import colour as colour_class
from dexter_drake.control_config import (ArmControl, HeadControl, quiescence_config, saccade_grid,
                                         touch_parameters)
from dexter_drake.predicate import Predicate
from dexter_drake.resources import (ARM_JOINTS, HAND_COUPLERS, HAND_JOINTS, HEAD_JOINTS, full_posture, get_frame,
                                    pd_gains, set_positions)
from dexter_drake.diagrams.station import make_station
from dexter_drake.control_laws import ReachLaw, SaccadeLaw, TouchLaw, TrackLaw
from dexter_drake.systems.controllers import Controller, LevelSpec, PrioritizedComposite, ReferenceIntegrator
from dexter_drake.systems.kinematics import Coupling, FramePoint, ResourceKinematics
from dexter_drake.systems.perception import SIGMA_PORTS, StereoPerception, connect_perception
from dexter_drake.systems.predicates import PredicateEvaluator
from dexter_drake.systems.schema_policy import ApproachReference

#: The fingertip REACHTOUCH's reach brings to the target (finger 3, the thumb).
TOUCH_POINT = "finger3_tip"

#: The hands' posture when REACHTOUCH starts (f1_spread, f1_inner, f2_inner,
#: f3_inner; rad): fingers nearly straight, so that the fingertips, where the
#: load cells are, are the lowest points of the hand and meet the object first.
HAND_PRESHAPE = (0.0, 0.15, 0.15, 0.15)

#: Each fingertip's contact point in its tip frame, m.
TIP_OFFSET = (0.0, 0.0, 0.006)


def _connect_level(builder, composite, level: str, ctrl) -> None:
    builder.Connect(ctrl.GetOutputPort("delta_tau"), composite.GetInputPort(f"{level}_delta_tau"))
    builder.Connect(ctrl.GetOutputPort("task_jacobian"), composite.GetInputPort(f"{level}_task_jacobian"))
    builder.Connect(ctrl.GetOutputPort("defined"), composite.GetInputPort(f"{level}_defined"))


def _add_predicate(builder, ctrl, quiescence, period: float, offset: float):
    pred = builder.AddSystem(PredicateEvaluator(ctrl.controller_name, quiescence_config(quiescence), period, offset))
    builder.Connect(ctrl.GetOutputPort("phi"), pred.GetInputPort("phi"))
    builder.Connect(ctrl.GetOutputPort("defined"), pred.GetInputPort("defined"))
    return pred


@dataclasses.dataclass
class HeadLayer:
    """Handles to what `add_head_layer` added.

    Attributes:
        kinematics: camera frames' poses and Jacobians (`left_camera_*`, `right_camera_*`).
        tracks: key -> track controller (sigma inputs left to the caller).
        saccade: the saccade controller.
        composite: tracks ◁ ... ◁ saccade; output `delta_tau` (head joints).
        predicates: controller key ("saccade" or a track key) -> PredicateEvaluator.
        reference: the head's ReferenceIntegrator (None without a station command port).
        config: the head block it was built from.
    """

    kinematics: object
    tracks: dict
    saccade: object
    composite: object
    predicates: dict
    reference: object
    config: HeadControl

    @property
    def controllers(self) -> dict:
        """key -> controller: the tracks, then "saccade"."""
        return {**self.tracks, "saccade": self.saccade}

    def connect_track_sigma(self, builder, key: str, left_blob, right_blob, stereo) -> None:
        """Feeds track `key` from the output ports of its colour's image blobs and stereo sigma."""
        track = self.tracks[key]
        builder.Connect(left_blob, track.GetInputPort("left_sigma"))
        builder.Connect(right_blob, track.GetInputPort("right_sigma"))
        builder.Connect(stereo, track.GetInputPort("stereo_sigma"))

    def connect_enable(self, builder, key: str, source) -> None:
        """Runs controller `key` (and its predicate) from an output port (> 0.5: running)."""
        builder.Connect(source, self.controllers[key].GetInputPort("enable"))
        if key in self.predicates:
            builder.Connect(source, self.predicates[key].GetInputPort("enable"))


def add_head_layer(builder, config: HeadControl, *, plant, camera: P.CameraModel, track_keys: Sequence[str],
                   position, command=None, lower=None, upper=None, predicates: bool = True,
                   saccade_target: Sequence[float] | None = None, colour: str | None = None,
                   prefix: str = "") -> HeadLayer:
    """Adds the head layer: kinematics, tracks, saccade, their composite, predicates, reference.

    Args:
        builder: a DiagramBuilder.
        config: the scenario's `control.head`.
        plant: the MultibodyPlant whose "head" model instance carries the cameras.
        camera: the cameras' intrinsics (both cameras share them).
        track_keys: one track per key, e.g. ["track.red"] (sigma connected by the caller).
        colour: the colour class named in the tracks' names (default: each
            key's suffix after "."; "selected" for the exploration's selector).
        position: output port of the head's measured joint angles (rad).
        command: the motor units' head reference input port; None: no reference
            integrator (an analysis loop closes the composite's output itself).
        lower, upper: the head's joint limits (the reference's clamp).
        predicates: add a predicate evaluator per controller.
        saccade_target: a fixed saccade target (pan, tilt; rad), for analysis;
            None: the saccade retargets over the config's grid.
        prefix: prefix of the added systems' names.
    """
    n = len(HEAD_JOINTS)
    period, offset = config.period, config.offset
    kin = builder.AddNamedSystem(f"{prefix}kinematics.head", ResourceKinematics(
        plant, HEAD_JOINTS, [FramePoint("left_camera", "left_camera", "head"),
                             FramePoint("right_camera", "right_camera", "head")], model_instance="head"))
    builder.Connect(position, kin.GetInputPort("position"))
    tracks = {}
    for key in track_keys:
        law = TrackLaw(n, camera, sigma=colour or key.split(".", 1)[-1], gains=config.track,
                       nominal_depth=config.track_nominal_depth)
        track = builder.AddSystem(Controller(law, period, offset))
        for side in ("left", "right"):
            builder.Connect(kin.GetOutputPort(f"{side}_camera_pose"), track.GetInputPort(f"{side}_camera_pose"))
            builder.Connect(kin.GetOutputPort(f"{side}_camera_jacobian"),
                            track.GetInputPort(f"{side}_camera_jacobian"))
        tracks[key] = track
    if saccade_target is None:
        saccade_law = SaccadeLaw(n, grid=saccade_grid(config.saccade_grid), gains=config.saccade,
                                 arrive=config.saccade_arrive)
    else:
        saccade_law = SaccadeLaw(n, gains=config.saccade, retarget=False, target=saccade_target)
    saccade = builder.AddSystem(Controller(saccade_law, period, offset))
    builder.Connect(position, saccade.GetInputPort("sigma"))
    cols = tuple(range(n))
    levels = [LevelSpec(k, c.law.m, cols) for k, c in tracks.items()] + [LevelSpec("saccade", saccade_law.m, cols)]
    composite = builder.AddNamedSystem(f"{prefix}SEARCHTRACK.composite", PrioritizedComposite(
        n, levels, config.composition_ratio, config.nullspace_damping))
    for key, ctrl in {**tracks, "saccade": saccade}.items():
        _connect_level(builder, composite, key, ctrl)
    preds = {}
    if predicates:
        preds["saccade"] = _add_predicate(builder, saccade, config.saccade_predicate, period, offset)
        for key, track in tracks.items():
            preds[key] = _add_predicate(builder, track, config.track_predicate, period, offset)
    reference = None
    if command is not None:
        reference = builder.AddNamedSystem(f"{prefix}reference.head", ReferenceIntegrator(
            n, period, lower, upper, max_lead=config.max_lead, offset=offset))
        builder.Connect(composite.GetOutputPort("delta_tau"), reference.GetInputPort("delta_tau"))
        builder.Connect(position, reference.GetInputPort("position_measured"))
        builder.Connect(reference.GetOutputPort("position"), command)
    return HeadLayer(kin, tracks, saccade, composite, preds, reference, config)


@dataclasses.dataclass
class LimbLayer:
    """Handles to what `add_limb_layer` added (one side).

    Attributes:
        side: "left" or "right".
        arm_kinematics: the grasp point's pose and Jacobian (`grasp_pose`,
            `grasp_jacobian`) and the palm face's (`palm_pose`, `palm_jacobian`).
        hand_kinematics: fingertips' poses and Jacobians (hand and arm columns).
        reaches: key -> reach controller.
        approaches: key -> its ApproachReference (empty with approach=False;
            then the caller feeds each reach's `sigma` itself).
        touch: the touch controller.
        composite: touch ◁ reaches; output `delta_tau` over [arm, hand] joints.
        split: the composite's output as [arm (0), hand (1)].
        predicates: key ("touch" or a reach key) -> PredicateEvaluator.
        references: resource -> ReferenceIntegrator (empty without a station).
        config: the arm block it was built from.
    """

    side: str
    arm_kinematics: object
    hand_kinematics: object
    reaches: dict
    approaches: dict
    touch: object
    composite: object
    split: object
    predicates: dict
    references: dict
    config: ArmControl

    @property
    def controllers(self) -> dict:
        """key -> controller: "touch", then the reaches."""
        return {"touch": self.touch, **self.reaches}

    def connect_reach_sigma(self, builder, key: str, stereo) -> None:
        """Feeds reach `key` (through its approach reference, if any) from a stereo sigma port."""
        if key in self.approaches:
            builder.Connect(stereo, self.approaches[key].GetInputPort("stereo"))
        else:
            builder.Connect(stereo, self.reaches[key].GetInputPort("sigma"))

    def connect_enable(self, builder, key: str, source) -> None:
        """Runs controller `key`, its predicate and (a reach) its approach reference."""
        builder.Connect(source, self.controllers[key].GetInputPort("enable"))
        if key in self.predicates:
            builder.Connect(source, self.predicates[key].GetInputPort("enable"))
        if key in self.approaches:
            builder.Connect(source, self.approaches[key].GetInputPort("enable"))


def grasp_offset(plant, resources, side: str) -> np.ndarray:
    """The grasp point in the palm-face frame: the fingertip `TOUCH_POINT` at the preshape, m.

    REACHTOUCH's reach drives this point (not the palm face) to the target, so
    that the fingertips, whose load cells are the touch's sigma, meet the object
    first. `resources`: the station's {name: Resource}.
    """
    context = plant.CreateDefaultContext()
    for res in resources.values():
        set_positions(plant, context, res, HAND_PRESHAPE if res.name.endswith("_hand") else res.home)
    arm = resources[f"{side}_arm"]
    X_WP = get_frame(plant, arm, "palm").CalcPoseInWorld(context)
    tip = get_frame(plant, arm, TOUCH_POINT).CalcPoseInWorld(context).translation()
    return np.asarray(X_WP.inverse().multiply(tip), dtype=float)


def add_limb_layer(builder, config: ArmControl, *, plant, side: str, reach_keys: Sequence[str],
                   arm_position, hand_position, fingertip_forces, grasp: Sequence[float],
                   closed: Sequence[float], hand_servo_stiffness: float | None, arm_servo_stiffness=None,
                   arm_command=None, hand_command=None, arm_limits=(None, None), hand_limits=(None, None),
                   shoulder=None, predicates: bool = True, approach: bool = True,
                   reach_target_offset=(0.0, 0.0, 0.0), colour: str | None = None,
                   prefix: str = "") -> LimbLayer:
    """Adds one side's limb layer: kinematics, reaches, touch, their composite, predicates, references.

    Args:
        builder: a DiagramBuilder.
        config: the scenario's `control.arm`.
        plant: the MultibodyPlant with model instances "<side>_arm" and "<side>_hand".
        side: "left" or "right".
        reach_keys: one reach per key, e.g. ["reach"] or ["reach.red", "reach.blue"].
        arm_position, hand_position: output ports of the measured joint angles, rad.
        fingertip_forces: output port of the fingertip forces (3 per fingertip, N, world).
        grasp: the grasp point in the palm-face frame, m (`grasp_offset`).
        closed: the fingers' fully closed positions, rad.
        hand_servo_stiffness: the fingers' PD kp, N m/rad; arm_servo_stiffness:
            the arm joints' (used when the touch moves the arm); None: ideal servos.
        arm_command, hand_command: the motor units' reference inputs; None: no
            reference integrators (an analysis loop closes the composite itself).
        arm_limits, hand_limits: (lower, upper) joint limits of the references' clamp.
        shoulder: the arm's shoulder centre (m, world), for the approach reference.
        predicates: add a predicate evaluator per controller.
        approach: put REACHTOUCH's approach reference in front of each reach
            (False: the caller feeds the reach's sigma directly, e.g. an analysis).
        reach_target_offset: the reach's target relative to its sigma, m (world).
        colour: the colour class named in the reaches' names (default: each
            key's suffix after ".").
        prefix: prefix of the added systems' names.
    """
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    arm, hand = f"{side}_arm", f"{side}_hand"
    na, nh = len(ARM_JOINTS), len(HAND_JOINTS)
    period, offset = config.period, config.offset
    arm_kin = builder.AddNamedSystem(f"{prefix}kinematics.{arm}", ResourceKinematics(
        plant, ARM_JOINTS, [FramePoint("grasp", "palm_face", hand, tuple(float(v) for v in grasp)),
                            FramePoint("palm", "palm_face", hand)], model_instance=arm))
    builder.Connect(arm_position, arm_kin.GetInputPort("position"))
    tips = [FramePoint(f"tip{i}", f"finger{i}_tip", hand, TIP_OFFSET) for i in (1, 2, 3)]
    hand_kin = builder.AddNamedSystem(f"{prefix}kinematics.{hand}", ResourceKinematics(
        plant, HAND_JOINTS, tips, [Coupling(*c) for c in HAND_COUPLERS], model_instance=hand,
        base_joints=ARM_JOINTS, base_model_instance=arm))
    builder.Connect(hand_position, hand_kin.GetInputPort("position"))
    builder.Connect(arm_position, hand_kin.GetInputPort("base_position"))

    reaches, approaches = {}, {}
    for key in reach_keys:
        sigma = f"stereo.{colour or key.split('.', 1)[-1]}"
        reach = builder.AddSystem(Controller(ReachLaw(na, sigma=sigma, tau=arm, gains=config.reach,
                                                      target_offset=reach_target_offset, period=period),
                                             period, offset))
        builder.Connect(arm_kin.GetOutputPort("grasp_pose"), reach.GetInputPort("hand_pose"))
        builder.Connect(arm_kin.GetOutputPort("grasp_jacobian"), reach.GetInputPort("hand_jacobian"))
        if approach:
            ap = config.approach
            ref = builder.AddSystem(ApproachReference(
                ap.offset, ap.slope, ap.rise, ap.latch, name=f"{prefix}approach[{side}].{key}",
                shoulder=shoulder, radius=ap.reach_radius, top=ap.top, period=period))
            builder.Connect(arm_kin.GetOutputPort("grasp_pose"), ref.GetInputPort("palm_pose"))
            builder.Connect(ref.GetOutputPort("stereo"), reach.GetInputPort("sigma"))
            approaches[key] = ref
        reaches[key] = reach

    moves_arm = config.touch_moves_arm
    base_servo = (tuple(float(k) for k in arm_servo_stiffness)
                  if moves_arm and arm_servo_stiffness is not None else None)
    params = touch_parameters(config, hand_servo_stiffness, base_servo)
    touch = builder.AddSystem(Controller(TouchLaw(
        nh, closing_joints=[1, 2, 3], sigma=f"fingertips.{side}", tau=f"{hand}+{arm}" if moves_arm else hand,
        params=params, gains=config.touch, n_base=na, closed=closed, drive_base=moves_arm,
        base_weight=config.touch_arm_weight, closing_max_step=config.closing_max_step), period, offset))
    builder.Connect(fingertip_forces, touch.GetInputPort("sigma"))
    builder.Connect(hand_position, touch.GetInputPort("position"))
    for i in (1, 2, 3):
        builder.Connect(hand_kin.GetOutputPort(f"tip{i}_jacobian"), touch.GetInputPort(f"tip{i}_jacobian"))
        builder.Connect(hand_kin.GetOutputPort(f"tip{i}_base_jacobian"), touch.GetInputPort(f"tip{i}_base_jacobian"))

    hand_cols = tuple(range(na, na + nh))
    levels = [LevelSpec("touch", touch.law.m, (*hand_cols, *range(na)), touch.law.n)]
    levels += [LevelSpec(k, r.law.m, tuple(range(na))) for k, r in reaches.items()]
    composite = builder.AddNamedSystem(f"{prefix}REACHTOUCH.composite[{side}]", PrioritizedComposite(
        na + nh, levels, config.composition_ratio))
    for key, ctrl in {"touch": touch, **reaches}.items():
        _connect_level(builder, composite, key, ctrl)
    split = builder.AddNamedSystem(f"{prefix}REACHTOUCH.split[{side}]", Demultiplexer([na, nh]))
    builder.Connect(composite.GetOutputPort("delta_tau"), split.get_input_port())

    preds = {}
    if predicates:
        for key, reach in reaches.items():
            preds[key] = _add_predicate(builder, reach, config.reach_predicate, period, offset)
        preds["touch"] = _add_predicate(builder, touch, config.touch_predicate, period, offset)
    references = {}
    for k, (r, position, command, (lo, hi), lead) in enumerate((
            (arm, arm_position, arm_command, arm_limits, config.arm_max_lead),
            (hand, hand_position, hand_command, hand_limits, config.hand_max_lead))):
        if command is None:
            continue
        integ = builder.AddNamedSystem(f"{prefix}reference.{r}", ReferenceIntegrator(
            na if r == arm else nh, period, lo, hi, max_lead=lead, offset=offset))
        builder.Connect(split.get_output_port(k), integ.GetInputPort("delta_tau"))
        builder.Connect(position, integ.GetInputPort("position_measured"))
        builder.Connect(integ.GetOutputPort("position"), command)
        references[r] = integ
    return LimbLayer(side, arm_kin, hand_kin, reaches, approaches, touch, composite, split, preds, references,
                     config)


def camera_model(station) -> P.CameraModel:
    """The pinhole model the head cameras share (`perception.CameraModel`)."""
    return station.info.cameras["left_camera"].pinhole


def add_station_head_layer(builder, station, station_system, track_keys: Sequence[str], *,
                           colour: str | None = None, prefix: str = "") -> HeadLayer:
    """`add_head_layer` on a station: its plant, cameras, head ports and limits, its scenario's config."""
    head = station.info.resources["head"]
    return add_head_layer(builder, station.info.scenario.control.head, plant=station.plant,
                          camera=camera_model(station), track_keys=track_keys,
                          position=station_system.GetOutputPort("head.position_measured"),
                          command=station_system.GetInputPort("head.position"),
                          lower=head.position_lower, upper=head.position_upper, colour=colour, prefix=prefix)


def add_station_limb_layer(builder, station, station_system, side: str, reach_keys: Sequence[str], *,
                           approach: bool = True, reach_target_offset=(0.0, 0.0, 0.0),
                           colour: str | None = None, prefix: str = "") -> LimbLayer:
    """`add_limb_layer` on a station side: its plant, ports, limits, servo gains and grasp point."""
    arm, hand = f"{side}_arm", f"{side}_hand"
    res = station.info.resources
    plant = station.plant
    shoulder = plant.GetFrameByName("dh_base", res[arm].model_instance).CalcPoseInWorld(
        plant.CreateDefaultContext()).translation()
    return add_limb_layer(
        builder, station.info.scenario.control.arm, plant=plant, side=side, reach_keys=reach_keys,
        arm_position=station_system.GetOutputPort(f"{arm}.position_measured"),
        hand_position=station_system.GetOutputPort(f"{hand}.position_measured"),
        fingertip_forces=station_system.GetOutputPort(f"{hand}.fingertip_forces"),
        grasp=grasp_offset(plant, res, side), closed=tuple(float(v) for v in res[hand].position_upper[1:4]),
        hand_servo_stiffness=float(pd_gains(hand)[0][1]), arm_servo_stiffness=pd_gains(arm)[0],
        arm_command=station_system.GetInputPort(f"{arm}.position"),
        hand_command=station_system.GetInputPort(f"{hand}.position"),
        arm_limits=(res[arm].position_lower, res[arm].position_upper),
        hand_limits=(res[hand].position_lower, res[hand].position_upper),
        shoulder=shoulder, approach=approach, reach_target_offset=reach_target_offset, colour=colour,
        prefix=prefix)


def add_perception(builder, station, station_system, colours: Sequence[str], kinematics, *,
                   depth: bool = True, gated: bool = False) -> StereoPerception:
    """One StereoPerception of the head cameras for `colours`, at the camera rate and the
    config's `head.perception_offset`, its camera poses from the head layer's kinematics
    (`gated`: with an `active` input, left to the caller to connect)."""
    perception = builder.AddSystem(StereoPerception(
        [colour_class(c) for c in colours], camera_model(station),
        period=1.0 / station.info.cameras["left_camera"].rate,
        offset=station.info.scenario.control.head.perception_offset, depth=depth, gated=gated))
    connect_perception(builder, perception, station_system, kinematics)
    return perception


@dataclasses.dataclass
class ControlledStation:
    """The station with perception and both control layers (the right limb), as one Diagram.

    Attributes:
        diagram: the Diagram (ports in this module's docstring).
        station: the Station inside it.
        head: the HeadLayer.
        limb: the LimbLayer.
        perception: the StereoPerception (ports `{c}_left_blob`, `{c}_right_blob`, `{c}_stereo`).
    """

    diagram: object
    station: object
    head: HeadLayer
    limb: LimbLayer
    perception: object

    @property
    def controllers(self) -> dict:
        """key -> controller, e.g. "track.red", "saccade", "touch", "reach.red"."""
        return {**self.head.controllers, **self.limb.controllers}

    @property
    def predicates(self) -> dict:
        return {**self.head.predicates, **self.limb.predicates}

    @property
    def references(self) -> dict:
        """resource -> ReferenceIntegrator."""
        return {"head": self.head.reference, **self.limb.references}

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.controllers)

    def controller_name(self, key: str) -> str:
        return self.controllers[key].controller_name

    def initialize_inputs(self, context) -> None:
        """Holds the resources the layers do not drive at home, and disables every controller."""
        for name, res in self.station.info.resources.items():
            if name not in self.references:
                self.diagram.GetInputPort(f"{name}.position").FixValue(context, res.home)
        for key in self.keys:
            self.enable(context, key, False)

    def enable(self, context, key: str, on: bool = True) -> None:
        """Runs (or stops) a controller: not running gives predicate X and a zero output."""
        self.diagram.GetInputPort(f"{key}.enable").FixValue(context, [1.0 if on else 0.0])

    def predicate(self, context, key: str) -> Predicate:
        return Predicate.from_value(float(self.diagram.GetOutputPort(f"{key}.predicate").Eval(context)[0]))

    def phi(self, context, key: str) -> float:
        return float(self.diagram.GetOutputPort(f"{key}.phi").Eval(context)[0])

    def set_positions(self, context, resource: str, q) -> None:
        """Moves a resource to q at rest, with its motor unit's and the layer's references.

        For the head, q may be (pan, tilt): the vergence is then neutral.
        """
        q = full_posture(resource, q)
        self.station.set_positions(context, resource, q)
        integ = self.references.get(resource)
        if integ is not None:
            integ.set_reference(integ.GetMyMutableContextFromRoot(context), q)


def make_controlled_station(scenario, meshcat=None, *, colours: Sequence[str] | None = None,
                            side: str = "right", reach_target_offset=(0.0, 0.0, 0.0),
                            **station_kwargs) -> ControlledStation:
    """Builds the station (with cameras), perception and both layers as one exported Diagram.

    Each primitive can be run alone through its `enable` input, and reach
    aims the grasp point at its colour's triangulated position (no approach
    reference: that is REACHTOUCH's, diagrams/schema.py), plus `reach_target_offset` (m).

    Args:
        scenario: a validated Scenario (its `control:` block sets every rate and gain).
        meshcat: optional Meshcat for the station.
        colours: colour classes to perceive, track and reach (default: the objects').
        side: which arm and hand reach and touch.
        station_kwargs: passed to `make_station`.
    """
    station = make_station(scenario, meshcat, cameras=True, **station_kwargs)
    if colours is None:
        colours = sorted({o.colour for o in scenario.objects})
    colours = list(colours)
    builder = DiagramBuilder()
    sta = builder.AddSystem(station.diagram)
    head = add_station_head_layer(builder, station, sta, [f"track.{c}" for c in colours])
    perception = add_perception(builder, station, sta, colours, head.kinematics)
    limb = add_station_limb_layer(builder, station, sta, side, [f"reach.{c}" for c in colours], approach=False,
                                  reach_target_offset=reach_target_offset)
    for c in colours:
        head.connect_track_sigma(builder, f"track.{c}", *(perception.sigma_port(c, p) for p in SIGMA_PORTS))
        limb.connect_reach_sigma(builder, f"reach.{c}", perception.sigma_port(c, "stereo"))
    for layer in (head, limb):
        for key, ctrl in layer.controllers.items():
            builder.ExportInput(ctrl.GetInputPort("enable"), f"{key}.enable")
            builder.ConnectInput(f"{key}.enable", layer.predicates[key].GetInputPort("enable"))
            for port in ("phi", "defined"):
                builder.ExportOutput(ctrl.GetOutputPort(port), f"{key}.{port}")
            for port in ("predicate", "phi_dot"):
                builder.ExportOutput(layer.predicates[key].GetOutputPort(port), f"{key}.{port}")
    for c in colours:
        for port in ("left_blob", "right_blob", "stereo"):
            builder.ExportOutput(perception.sigma_port(c, port), f"perception.{c}.{port}")
    driven = {"head", *limb.references}
    builder.ExportOutput(head.reference.GetOutputPort("position"), "head.reference")
    for r, integ in limb.references.items():
        builder.ExportOutput(integ.GetOutputPort("position"), f"{r}.reference")
    for i in range(sta.num_input_ports()):
        port = sta.get_input_port(i)
        if port.get_name().split(".")[0] not in driven:
            builder.ExportInput(port, port.get_name())
    for i in range(sta.num_output_ports()):
        port = sta.get_output_port(i)
        builder.ExportOutput(port, port.get_name())
    diagram = builder.Build()
    diagram.set_name("controlled_station")
    return ControlledStation(diagram=diagram, station=station, head=head, limb=limb, perception=perception)

