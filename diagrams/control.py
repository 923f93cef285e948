"""The control layer on the Dexter station: perception, controllers, predicates, references.

`add_control_layer(builder, station)` wires, into a builder that already holds
the station's Diagram:

* perception: one `StereoPerception` on the head cameras segmenting every
  colour class (camera poses from the head's own kinematics; depth for
  extended blobs);
* kinematics: `ResourceKinematics` for the head (camera frames), the arm (palm
  point) and the hand (fingertips, carried by the arm);
* controllers: `track(sigma=left_image.<c>+right_image.<c>, tau=head)` and
  `reach(sigma=stereo.<c>, tau=<side>_arm)` per colour c,
  `saccade(sigma=head_joints, tau=head)` and
  `touch(sigma=fingertips.<side>, tau=<side>_hand)`;
* one predicate evaluator per controller;
* composition: the head's controllers in priority order tracks ◁ ... then
  saccade (SEARCHTRACK = saccade ◁ track), the arm's and hand's as
  reach ◁ touch (REACHTOUCH); a level that is disabled or has no stimulus
  neither acts nor constrains, so enabling a subset selects the control law;
* reference integrators: q_ref += delta_tau into the station's
  `{head, <side>_arm, <side>_hand}.position`.

`make_controlled_station(scenario)` builds the station with the layer and
exports, per controller key k ("track.red", "reach.red", "saccade", "touch"):
input `k.enable`; outputs `k.predicate`, `k.phi`, `k.phi_dot`, `k.defined`;
plus `perception.<c>.left_blob|right_blob|stereo`, `{r}.reference` and every
station output under its own name. Station inputs the layer does not drive
(the other arm and hand) are exported under their own names.

Rates: arm and hand at 25 Hz; head, perception and their predicates at the
camera rate, perception 1 ms and the head 2 ms after each camera sample.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

from dexter_drake import perception as P
from dexter_drake.colours import colour as colour_class
from dexter_drake.predicate import Predicate, QuiescenceConfig
from dexter_drake.resources import ARM_JOINTS, HAND_COUPLERS, HAND_JOINTS, HEAD_JOINTS

# Predicate thresholds per controller (epsilon_phi in phi units per second,
# filter time constant, hold, release; docs/control_basis.md says why).
PREDICATE_CONFIGS: dict[str, QuiescenceConfig] = {
    "track": QuiescenceConfig(epsilon=30.0, filter_time_constant=0.15, hold=0.3, release=0.2),
    "saccade": QuiescenceConfig(epsilon=2e-3, filter_time_constant=0.15, hold=0.3, release=0.2),
    "reach": QuiescenceConfig(epsilon=1.5e-4, filter_time_constant=0.1, hold=0.3, release=0.2),
    "touch": QuiescenceConfig(epsilon=0.2, filter_time_constant=0.1, hold=0.3, release=0.2),
}
PERCEPTION_OFFSET = 0.001  # s after each camera sample
HEAD_OFFSET = 0.002  # s after each camera sample
# Where reach puts the palm face relative to the triangulated target, m (world),
# and which way the palm faces: 10 cm above it, palm down (closer, the hand hides
# the object from the head cameras; docs/control_basis.md).
REACH_TARGET_OFFSET = (0.0, 0.0, 0.10)
REACH_APPROACH = (0.0, 0.0, -1.0)
COMPOSITION_RATIO = 1.0
# How far a reference may lead the measured position, rad. The hand's PD is soft
# (kp 0.8 N m/rad), so pressing with the reference force needs a lead of ~0.25 rad.
ARM_MAX_LEAD = 0.3
HAND_MAX_LEAD = 0.6
CONTACT_STIFFNESS = 5000.0  # N/m: estimate of the station's fingertip point contact


def touch_parameters(hand: str, arm: str | None = None):
    """Touch's parameters on the station: the stiffness estimate is the PD servo's.

    A fingertip pressed against a surface is held by the finger's PD servo
    (kp, soft: 0.8 N m/rad) in series with the contact (stiff: the station's
    point contact gives a few kN/m), so touch is told both; with `arm` (a
    touch that also moves the arm) the arm's servos too.
    """
    from dexter_drake.potentials import TouchParameters
    from dexter_drake.resources import pd_gains

    kp = float(pd_gains(hand)[0][1])
    base = None if arm is None else tuple(float(k) for k in pd_gains(arm)[0])
    return TouchParameters(stiffness=CONTACT_STIFFNESS, servo_stiffness=kp, closing_lever=0.005,
                           base_servo_stiffness=base)


@dataclasses.dataclass
class ControllerHandle:
    """A controller in the layer and its predicate evaluator.

    Attributes:
        key: the layer's short key, e.g. "reach.red".
        controller: the `Controller` system (its name is the controller's name by parts).
        predicate: its `PredicateEvaluator`.
        resource: the resource tau it drives.
    """

    key: str
    controller: object
    predicate: object
    resource: str

    @property
    def name(self) -> str:
        return self.controller.controller_name


@dataclasses.dataclass
class ControlLayer:
    """Handles to everything `add_control_layer` added."""

    controllers: dict[str, ControllerHandle]
    perception: object  # the StereoPerception (ports `{c}_left_blob`, `{c}_right_blob`, `{c}_stereo`)
    kinematics: dict[str, object]
    composites: dict[str, object]
    integrators: dict[str, object]
    side: str

    @property
    def colours(self) -> tuple[str, ...]:
        """The colour classes perceived, tracked and reached."""
        return tuple(c.name for c in self.perception.colours)


def add_control_layer(builder, station, station_system=None, *, colours: Sequence[str] | None = None,
                      side: str = "right", arm_period: float | None = None,
                      reach_target_offset=REACH_TARGET_OFFSET) -> ControlLayer:
    """Adds perception, controllers, predicates, composition and references to a builder.

    Args:
        builder: a DiagramBuilder holding the station's Diagram.
        station: the `Station` (diagrams.station.make_station); built with cameras.
        station_system: the station Diagram as added to `builder` (default
            station.diagram).
        colours: colour classes to perceive, track and reach (default: the
            scenario objects' colours).
        side: "right" or "left": which arm and hand reach and touch.
        arm_period: arm/hand control period, s (default ARM_CONTROL_PERIOD).
        reach_target_offset: palm-face target relative to the triangulated object, m.

    Returns:
        A ControlLayer.
    """
    from pydrake.systems.primitives import Demultiplexer

    from dexter_drake.systems.controllers import (
        ARM_CONTROL_PERIOD, HEAD_NULLSPACE_DAMPING, Controller, Coupling, FramePoint, LevelSpec,
        PrioritizedComposite, ReachLaw, ReferenceIntegrator, ResourceKinematics, SaccadeLaw, TouchLaw, TrackLaw)
    from dexter_drake.systems.perception import StereoPerception, connect_perception
    from dexter_drake.systems.predicates import PredicateEvaluator

    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    sta = station_system if station_system is not None else station.diagram
    info = station.info
    if not info.cameras:
        raise ValueError("the control layer needs a station built with cameras")
    if colours is None:
        colours = sorted({o.colour for o in info.scenario.objects})
    colours = list(colours)
    arm_period = arm_period or ARM_CONTROL_PERIOD
    cam_model = info.cameras["left_camera"]
    camera = P.CameraModel(cam_model.width, cam_model.height, cam_model.fov_y)
    head_period = 1.0 / cam_model.rate
    arm, hand = f"{side}_arm", f"{side}_hand"
    res = info.resources
    plant = station.plant

    # Kinematics.
    head_kin = builder.AddNamedSystem("kinematics.head", ResourceKinematics(
        plant, HEAD_JOINTS, [FramePoint("left_camera", "left_camera", "head"),
                             FramePoint("right_camera", "right_camera", "head")], model_instance="head"))
    arm_kin = builder.AddNamedSystem(f"kinematics.{arm}", ResourceKinematics(
        plant, ARM_JOINTS, [FramePoint("palm", "palm_face", hand)], model_instance=arm))
    tips = [FramePoint(f"tip{i}", f"finger{i}_tip", hand, (0.0, 0.0, 0.006)) for i in (1, 2, 3)]
    hand_kin = builder.AddNamedSystem(f"kinematics.{hand}", ResourceKinematics(
        plant, HAND_JOINTS, tips, [Coupling(*c) for c in HAND_COUPLERS], model_instance=hand,
        base_joints=ARM_JOINTS, base_model_instance=arm))
    builder.Connect(sta.GetOutputPort("head.position_measured"), head_kin.get_input_port())
    builder.Connect(sta.GetOutputPort(f"{arm}.position_measured"), arm_kin.get_input_port())
    builder.Connect(sta.GetOutputPort(f"{hand}.position_measured"), hand_kin.GetInputPort("position"))
    builder.Connect(sta.GetOutputPort(f"{arm}.position_measured"), hand_kin.GetInputPort("base_position"))

    # Perception: one system for the stereo pair, every colour.
    perception = builder.AddSystem(StereoPerception([colour_class(c) for c in colours], camera, head_period,
                                                    offset=PERCEPTION_OFFSET))
    connect_perception(builder, perception, sta, head_kin)

    handles: dict[str, ControllerHandle] = {}

    def add(key, law, period, offset, resource, kind):
        ctrl = builder.AddSystem(Controller(law, period, offset))
        pred = builder.AddSystem(PredicateEvaluator(law.name, PREDICATE_CONFIGS[kind], period, offset))
        builder.Connect(ctrl.GetOutputPort("phi"), pred.GetInputPort("phi"))
        builder.Connect(ctrl.GetOutputPort("defined"), pred.GetInputPort("defined"))
        handles[key] = ControllerHandle(key, ctrl, pred, resource)
        return ctrl

    for c in colours:
        ctrl = add(f"track.{c}", TrackLaw(len(HEAD_JOINTS), camera, sigma=c), head_period, HEAD_OFFSET, "head",
                   "track")
        for s in ("left", "right"):
            builder.Connect(perception.sigma_port(c, f"{s}_blob"), ctrl.GetInputPort(f"{s}_sigma"))
            builder.Connect(head_kin.GetOutputPort(f"{s}_camera_pose"), ctrl.GetInputPort(f"{s}_camera_pose"))
            builder.Connect(head_kin.GetOutputPort(f"{s}_camera_jacobian"),
                            ctrl.GetInputPort(f"{s}_camera_jacobian"))
        builder.Connect(perception.sigma_port(c, "stereo"), ctrl.GetInputPort("stereo_sigma"))
    head_lo, head_hi = res["head"].position_lower, res["head"].position_upper
    grid_margin = 0.1
    from dexter_drake.potentials import SaccadeGrid
    grid = SaccadeGrid((head_lo[0] + grid_margin, head_hi[0] - grid_margin),
                       (head_lo[1] + grid_margin, head_hi[1] - grid_margin), (5, 3))
    ctrl = add("saccade", SaccadeLaw(len(HEAD_JOINTS), grid=grid), head_period, HEAD_OFFSET, "head", "saccade")
    builder.Connect(sta.GetOutputPort("head.position_measured"), ctrl.GetInputPort("sigma"))

    for c in colours:
        ctrl = add(f"reach.{c}", ReachLaw(len(ARM_JOINTS), sigma=f"stereo.{c}", tau=arm,
                                          target_offset=reach_target_offset, approach=REACH_APPROACH),
                   arm_period, 0.0, arm, "reach")
        builder.Connect(perception.sigma_port(c, "stereo"), ctrl.GetInputPort("sigma"))
        builder.Connect(arm_kin.GetOutputPort("palm_pose"), ctrl.GetInputPort("hand_pose"))
        builder.Connect(arm_kin.GetOutputPort("palm_jacobian"), ctrl.GetInputPort("hand_jacobian"))
    closed = tuple(float(v) for v in res[hand].position_upper[1:4])
    touch_params = touch_parameters(hand)
    ctrl = add("touch", TouchLaw(len(HAND_JOINTS), closing_joints=[1, 2, 3], sigma=f"fingertips.{side}", tau=hand,
                                 n_base=len(ARM_JOINTS), closed=closed, params=touch_params),
               arm_period, 0.0, hand, "touch")
    builder.Connect(sta.GetOutputPort(f"{hand}.fingertip_forces"), ctrl.GetInputPort("sigma"))
    builder.Connect(sta.GetOutputPort(f"{hand}.position_measured"), ctrl.GetInputPort("position"))
    for i in (1, 2, 3):
        builder.Connect(hand_kin.GetOutputPort(f"tip{i}_jacobian"), ctrl.GetInputPort(f"tip{i}_jacobian"))
        builder.Connect(hand_kin.GetOutputPort(f"tip{i}_base_jacobian"), ctrl.GetInputPort(f"tip{i}_base_jacobian"))

    # Composition.
    head_keys = [f"track.{c}" for c in colours] + ["saccade"]
    head_comp = builder.AddNamedSystem("SEARCHTRACK.composite", PrioritizedComposite(
        len(HEAD_JOINTS), [LevelSpec(k, handles[k].controller.law.m, tuple(range(len(HEAD_JOINTS))))
                           for k in head_keys], COMPOSITION_RATIO, HEAD_NULLSPACE_DAMPING))
    n_arm, n_hand = len(ARM_JOINTS), len(HAND_JOINTS)
    hand_cols = tuple(range(n_arm, n_arm + n_hand))
    limb_levels = [LevelSpec("touch", 3, (*hand_cols, *range(n_arm)), n_hand)]
    limb_levels += [LevelSpec(f"reach.{c}", handles[f"reach.{c}"].controller.law.m, tuple(range(n_arm)))
                    for c in colours]
    limb_comp = builder.AddNamedSystem("REACHTOUCH.composite", PrioritizedComposite(
        n_arm + n_hand, limb_levels, COMPOSITION_RATIO))
    for comp, keys in ((head_comp, head_keys), (limb_comp, ["touch"] + [f"reach.{c}" for c in colours])):
        for k in keys:
            ctrl = handles[k].controller
            builder.Connect(ctrl.GetOutputPort("delta_tau"), comp.GetInputPort(f"{k}_delta_tau"))
            builder.Connect(ctrl.GetOutputPort("task_jacobian"), comp.GetInputPort(f"{k}_task_jacobian"))
            builder.Connect(ctrl.GetOutputPort("defined"), comp.GetInputPort(f"{k}_defined"))

    # Reference integration into the motor units.
    integrators = {}
    head_int = builder.AddNamedSystem("reference.head", ReferenceIntegrator(
        len(HEAD_JOINTS), head_period, head_lo, head_hi, offset=HEAD_OFFSET))
    builder.Connect(head_comp.get_output_port(), head_int.GetInputPort("delta_tau"))
    integrators["head"] = head_int
    split = builder.AddNamedSystem("REACHTOUCH.split", Demultiplexer([n_arm, n_hand]))
    builder.Connect(limb_comp.get_output_port(), split.get_input_port())
    for k, r in enumerate((arm, hand)):
        integ = builder.AddNamedSystem(f"reference.{r}", ReferenceIntegrator(
            res[r].size, arm_period, res[r].position_lower, res[r].position_upper,
            max_lead=HAND_MAX_LEAD if r == hand else ARM_MAX_LEAD))
        builder.Connect(split.get_output_port(k), integ.GetInputPort("delta_tau"))
        integrators[r] = integ
    for r, integ in integrators.items():
        builder.Connect(sta.GetOutputPort(f"{r}.position_measured"), integ.GetInputPort("position_measured"))
        builder.Connect(integ.GetOutputPort("position"), sta.GetInputPort(f"{r}.position"))

    return ControlLayer(controllers=handles, perception=perception,
                        kinematics={"head": head_kin, arm: arm_kin, hand: hand_kin},
                        composites={"SEARCHTRACK": head_comp, "REACHTOUCH": limb_comp},
                        integrators=integrators, side=side)


@dataclasses.dataclass
class ControlledStation:
    """The station with its control layer, as one Diagram.

    Attributes:
        diagram: the Diagram (ports in this module's docstring).
        station: the Station inside it.
        layer: handles to the control layer's systems.
    """

    diagram: object
    station: object
    layer: ControlLayer

    @property
    def keys(self) -> tuple[str, ...]:
        """The controllers' keys, e.g. ("track.red", "saccade", "reach.red", "touch")."""
        return tuple(self.layer.controllers)

    def controller_name(self, key: str) -> str:
        return self.layer.controllers[key].name

    def initialize_inputs(self, context) -> None:
        """Holds the resources the layer does not drive at home, and disables every controller."""
        for name, res in self.station.info.resources.items():
            if name not in self.layer.integrators:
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
        from dexter_drake.resources import full_posture

        q = full_posture(resource, q)
        self.station.set_positions(context, resource, q)
        integ = self.layer.integrators.get(resource)
        if integ is not None:
            integ.set_reference(integ.GetMyMutableContextFromRoot(context), q)


def make_controlled_station(scenario, meshcat=None, *, colours: Sequence[str] | None = None,
                            side: str = "right", reach_target_offset=REACH_TARGET_OFFSET,
                            **station_kwargs) -> ControlledStation:
    """Builds the station (with cameras) and its control layer as one exported Diagram.

    Args:
        scenario: a validated Scenario.
        meshcat: optional Meshcat for the station.
        colours, side, reach_target_offset: see `add_control_layer`.
        station_kwargs: passed to `make_station`.
    """
    from pydrake.systems.framework import DiagramBuilder

    from dexter_drake.diagrams.station import make_station

    station = make_station(scenario, meshcat, cameras=True, **station_kwargs)
    builder = DiagramBuilder()
    sta = builder.AddSystem(station.diagram)
    layer = add_control_layer(builder, station, sta, colours=colours, side=side,
                              reach_target_offset=reach_target_offset)
    for key, h in layer.controllers.items():
        builder.ExportInput(h.controller.GetInputPort("enable"), f"{key}.enable")
        builder.ConnectInput(f"{key}.enable", h.predicate.GetInputPort("enable"))
        for port in ("phi", "defined"):
            builder.ExportOutput(h.controller.GetOutputPort(port), f"{key}.{port}")
        for port in ("predicate", "phi_dot"):
            builder.ExportOutput(h.predicate.GetOutputPort(port), f"{key}.{port}")
    for c in layer.colours:
        for port in ("left_blob", "right_blob", "stereo"):
            builder.ExportOutput(layer.perception.sigma_port(c, port), f"perception.{c}.{port}")
    for r, integ in layer.integrators.items():
        builder.ExportOutput(integ.GetOutputPort("position"), f"{r}.reference")
    for i in range(sta.num_input_ports()):
        port = sta.get_input_port(i)
        if port.get_name().split(".")[0] not in layer.integrators:
            builder.ExportInput(port, port.get_name())
    for i in range(sta.num_output_ports()):
        port = sta.get_output_port(i)
        builder.ExportOutput(port, port.get_name())
    diagram = builder.Build()
    diagram.set_name("controlled_station")
    return ControlledStation(diagram=diagram, station=station, layer=layer)
