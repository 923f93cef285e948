"""Wiring schemas into diagrams, and running them on a live Simulator.

`SchemaExecutor` runs one execution of a top-level `SchemaPolicy` at a time on
a live Context without restarting the Simulator: it sets the diagram's `run`
input to a new execution number, advances until the schema's outcome is set,
and reads the outcome, the MMI reward and the duration. Learning is the same
loop with a learning SchemaPolicy: the Q updates happen in its events, and the
learner stays in the Context between executions.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from dexter_drake.schema import Outcome
from dexter_drake.schema_learning import RunState, Transition
from dexter_drake.systems.schema_policy import SchemaPolicy


@dataclasses.dataclass
class ExecutionResult:
    """What one schema execution did.

    Attributes:
        schema: e.g. "REACHTOUCH(red)".
        outcome: success, failure or undefined.
        mmi_reward: MMI reward collected.
        duration_s: simulated time from start to end, s.
        wall_s: wall-clock time of the execution, s.
        episode: the execution number.
        arm: the arm bound by REACHTOUCH ("" otherwise).
        features: the paper's f measured on sigma just before the start.
        transitions: the decision steps taken.
    """

    schema: str
    outcome: Outcome
    mmi_reward: float
    duration_s: float
    wall_s: float
    episode: int
    arm: str = ""
    features: list[float] = dataclasses.field(default_factory=list)
    transitions: list[Transition] = dataclasses.field(default_factory=list)

    def to_json(self) -> dict:
        """The one-line JSON of `dexter-drake run-schema --json`."""
        return {"schema": self.schema, "outcome": self.outcome.value, "mmi_reward": self.mmi_reward,
                "duration_s": round(self.duration_s, 6), "arm": self.arm,
                "features": [float(x) for x in self.features]}


class SchemaExecutor:
    """Runs executions of a schema on a live Simulator.

    Args:
        simulator: a Simulator of the diagram that holds `policy`.
        policy: the top-level SchemaPolicy.
        run_port: the diagram's input port wired to `policy`'s `run` input.
        poll: simulated time between checks of the outcome, s.
        slack: extra simulated time allowed beyond the schema's time limit, s.
    """

    def __init__(self, simulator, policy: SchemaPolicy, run_port, *, poll: float = 0.2,
                 slack: float = 1.0):
        self._simulator = simulator
        self._policy = policy
        self._run_port = run_port
        self._poll = poll
        self._slack = slack

    @property
    def policy(self) -> SchemaPolicy:
        return self._policy

    def policy_context(self):
        return self._policy.GetMyContextFromRoot(self._simulator.get_context())

    def run_state(self) -> RunState:
        return self._policy.run_state(self.policy_context())

    def start(self, episode: int | None = None) -> int:
        """Starts execution `episode` (default: the next number) at the current time."""
        if episode is None:
            episode = self.run_state().episode + 1
        self._run_port.FixValue(self._simulator.get_mutable_context(), [float(episode)])
        return int(episode)

    def stop(self) -> None:
        """Stops the schema (its predicate becomes X at the next decision tick)."""
        self._run_port.FixValue(self._simulator.get_mutable_context(), [0.0])

    def advance(self, dt: float | None = None) -> RunState:
        """Advances the simulation by `dt` (default: one poll) and returns the run state."""
        context = self._simulator.get_context()
        self._simulator.AdvanceTo(context.get_time() + (self._poll if dt is None else dt))
        return self.run_state()

    def run(self, name: str, episode: int | None = None, *, arm: Callable[[], str] | None = None,
            features: list[float] | None = None) -> ExecutionResult:
        """Runs one execution to its end and returns what happened.

        Args:
            name: the schema's name for the result, e.g. "REACHTOUCH(red)".
            episode: the execution number (default: the next one).
            arm: polled while the execution runs; the last non-empty answer is
                the bound arm reported.
            features: the features measured before the start.
        """
        wall = time.perf_counter()
        episode = self.start(episode)
        t0 = self._simulator.get_context().get_time()
        limit = self._policy.params.limit(self._policy.spec) + self._slack
        bound = ""
        while True:
            run = self.advance()
            if arm is not None:
                bound = arm() or bound  # the binding is released when the execution ends
            if run.episode == episode and not run.running and run.outcome is not None:
                break
            if self._simulator.get_context().get_time() - t0 > limit:
                break
        run = self.run_state()
        outcome = run.outcome if run.outcome is not None else Outcome.FAILURE
        end = run.ended_at if run.outcome is not None else self._simulator.get_context().get_time()
        return ExecutionResult(schema=name, outcome=outcome, mmi_reward=run.mmi_reward,
                               duration_s=end - run.started_at, wall_s=time.perf_counter() - wall,
                               episode=episode, arm=bound, features=features or [],
                               transitions=list(run.history))


# ---------------------------------------------------------------------------
# The schemas on the station: perception, controllers, predicates, policies.

@dataclasses.dataclass(frozen=True)
class PredicateSettings:
    """Quiescence detectors of the schema's controllers (epsilon_phi in phi units per s).

    The default is the control layer's (`dexter_drake.diagrams.control.PREDICATE_CONFIGS`).

    Attributes:
        saccade, track, reach, touch: `dexter_drake.predicate.QuiescenceConfig`
            of each controller's predicate. phi units: saccade rad^2, track
            px^2, reach m^2, touch N^2 (all 1/2 |error|^2).
    """

    saccade: object = None
    track: object = None
    reach: object = None
    touch: object = None

    @staticmethod
    def default() -> "PredicateSettings":
        from dexter_drake.predicate import QuiescenceConfig

        from dexter_drake.diagrams.control import PREDICATE_CONFIGS

        del QuiescenceConfig
        return PredicateSettings(**{k: PREDICATE_CONFIGS[k] for k in ("saccade", "track", "reach", "touch")})


#: REACHTOUCH's reach reference (systems.schema_policy.ApproachReference):
#: (offset, slope, rise). Over the target the grasp point (`grasp_offset`, the
#: fingertips' centroid) aims at it, so the fingertips land on the object;
#: further away the reference is raised by up to 15 cm, so the hand comes down
#: from above instead of sweeping the object sideways.
REACH_APPROACH = (0.0, 1.0, 0.15, 0.06)

#: REACHTOUCH aims the touch point at the top of the object (x raised by the
#: radius of the sphere of its estimated volume), not at its centre.
REACH_ON_TOP = True


def _reach_gains():
    from dexter_drake.systems.controllers import Gains

    # Slower than the control layer's default (max 0.06 rad per period): a
    # gentle approach, about 0.5 rad/s per joint at most.
    return Gains(0.3, 0.03, 0.02)


#: c_reach ◁ c_touch bounds the reach (inferior) to this fraction of the touch's
#: increment once the touch is defined: 0, so the arm holds still from the first
#: fingertip contact and only the fingers move (with 0.25 the reach, still
#: pulling the touch point onto the ball's top while another fingertip was in
#: contact, dragged that fingertip off the ball: 8 of 10 placements succeeded,
#: against 10 of 10 with 0; docs/schemas.md).
REACH_TOUCH_RATIO = 0.0

#: REACHTOUCH's touch moves the arm as well as the fingers (TouchLaw
#: drive_base): it regulates the fingertip forces through hand and arm, so a
#: fingertip the arm has pinned against the table is relieved by lifting the
#: hand (with the fingers alone it was held at 16 N and the touch never
#: quiesced; docs/schemas.md). False: the touch moves the fingers only.
TOUCH_MOVES_ARM = True
#: ... with this weight on the arm's joints in its increment (the fingers' is 1).
TOUCH_ARM_WEIGHT = 0.05


#: The fingertip REACHTOUCH's reach brings to the target (finger 3, the thumb).
TOUCH_POINT = "finger3_tip"


#: The hands' posture when REACHTOUCH starts (f1_spread, f1_inner, f2_inner,
#: f3_inner; rad): fingers nearly straight, so that the fingertips, where the
#: load cells are, are the lowest points of the hand and meet the object first.
HAND_PRESHAPE = (0.0, 0.15, 0.15, 0.15)


#: Reach radius of an arm from its shoulder centre, m (WAM: 0.91 m shoulder to
#: flange, plus the hand to its palm face; a little less, to leave a margin).
REACH_RADIUS = 0.95


@dataclasses.dataclass
class SchemaStation:
    """A station with a schema (and its sub-schemas) wired onto the control layer.

    Attributes:
        diagram: the Diagram; input `run` starts/stops the top-level schema.
        station: the Station inside it.
        policy: the top-level SchemaPolicy.
        sub_policies: sub-schema policies by name (REACHTOUCH: {"SEARCHTRACK": ...}).
        perception: the schema's sigma: `left_blob`, `right_blob`, `stereo` of its colour.
        binding: the ArmBinding (REACHTOUCH) or None.
        colour: the colour class.
    """

    diagram: object
    station: object
    policy: SchemaPolicy
    sub_policies: dict
    perception: object
    binding: object
    colour: str

    def features(self, context) -> list[float]:
        """The paper's f on sigma now: f_s = [u, v, u_dot, v_dot, gamma_u] (left image) for
        SEARCHTRACK, f_r = [x, y, z, x_dot, y_dot, z_dot, gamma_x] for REACHTOUCH; [] if the
        stimulus is not in view."""
        from dexter_drake import perception as P

        sub = self.perception.GetMyContextFromRoot(context)
        if self.policy.spec.name == "SEARCHTRACK":
            b = np.asarray(self.perception.GetOutputPort("left_blob").Eval(sub))
            if b[P.BLOB_FOUND] < 0.5:
                return []
            return [float(x) for x in (b[P.BLOB_U], b[P.BLOB_V], b[P.BLOB_UDOT], b[P.BLOB_VDOT], b[P.BLOB_AREA])]
        s = np.asarray(self.perception.GetOutputPort("stereo").Eval(sub))
        if s[P.STEREO_FOUND] < 0.5:
            return []
        return [float(x) for x in (*s[P.STEREO_X], *s[P.STEREO_XDOT], s[P.STEREO_VOLUME])]

    def set_positions(self, context, resource: str, q) -> None:
        """Puts a resource at q (rad) at rest, with its motor unit's reference (root context)."""
        from dexter_drake.resources import full_posture, set_positions

        res = self.station.info.resources[resource]
        q = full_posture(resource, q)  # the head also takes (pan, tilt): neutral vergence
        set_positions(self.station.plant, self.station.plant.GetMyMutableContextFromRoot(context), res, q)
        units = self.station.diagram.GetSubsystemByName("motor_units")
        units.set_reference(units.GetMyMutableContextFromRoot(context), res, q)

    def set_object_position(self, context, name: str, position) -> None:
        """Places a ball at rest at `position` (m, world; root context)."""
        from dexter_drake.dexter_model import set_object_position

        set_object_position(self.station.plant, self.station.plant.GetMyMutableContextFromRoot(context),
                            name, position)

    def park_object(self, context, name: str) -> None:
        """Puts a ball out of every camera's view (root context)."""
        self.set_object_position(context, name, self.station.info.scene.park_positions[name])

    def arm(self, context) -> str:
        """The arm REACHTOUCH bound ("" if none, or for SEARCHTRACK)."""
        if self.binding is None:
            return ""
        return self.binding.bound_arm(self.binding.GetMyContextFromRoot(context))


def _kinematics(builder, station, resource: str, points, couplings=()):
    from dexter_drake.systems.controllers import FramePoint, ResourceKinematics

    plant = station.plant
    res = station.info.resources[resource]
    instance = plant.GetModelInstanceName(res.model_instance)
    frame_points = [FramePoint(name, res.frames[name][1], res.frames[name][0]) for name in points]
    kin = builder.AddNamedSystem(f"{resource}_kinematics", ResourceKinematics(
        plant, list(res.joint_names), frame_points, list(couplings), instance))
    builder.Connect(station.diagram.GetOutputPort(f"{resource}.position_measured"), kin.GetInputPort("position"))
    return kin


def _integrator(builder, station, sd, resource: str):
    from dexter_drake.systems.controllers import ReferenceIntegrator

    res = station.info.resources[resource]
    integ = builder.AddNamedSystem(f"{resource}_reference", ReferenceIntegrator(
        res.size, lower=res.position_lower, upper=res.position_upper))
    builder.Connect(sd.GetOutputPort(f"{resource}.position_measured"), integ.GetInputPort("position_measured"))
    builder.Connect(integ.GetOutputPort("position"), sd.GetInputPort(f"{resource}.position"))
    return integ


def _predicate(builder, controller, config, enable_source):
    from dexter_drake.systems.predicates import PredicateEvaluator

    p = builder.AddSystem(PredicateEvaluator(controller.controller_name, config))
    builder.Connect(controller.GetOutputPort("phi"), p.GetInputPort("phi"))
    builder.Connect(controller.GetOutputPort("defined"), p.GetInputPort("defined"))
    builder.Connect(enable_source, p.GetInputPort("enable"))
    builder.Connect(enable_source, controller.GetInputPort("enable"))
    return p


def _add_searchtrack(builder, station, sd, colour: str, settings: PredicateSettings,
                     learner, params, *, learn: bool, seed: int, name: str = "SEARCHTRACK", seen=None):
    """Head layer (perception, c_saccade, c_track, c_saccade ◁ c_track) and its policy.

    `seen`: an already wired system with `left_blob`, `right_blob`, `stereo`
    outputs to use as sigma instead of a new perception of `colour` (the
    exploration diagram's sigma selector, diagrams/exploration.py).
    """
    from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, Multiplexer

    from dexter_drake import perception as P
    from dexter_drake.colours import colour as colour_class
    from dexter_drake.schema import SEARCHTRACK
    from dexter_drake.systems.controllers import (HEAD_NULLSPACE_DAMPING, Controller, LevelSpec,
                                                  PrioritizedComposite, SaccadeLaw, TrackLaw)
    from dexter_drake.systems.perception import SIGMA_PORTS, StereoPerception, connect_perception
    from dexter_drake.systems.robot_world import SigmaSelector

    cam = station.info.cameras["left_camera"]
    camera = P.CameraModel(cam.width, cam.height, cam.fov_y)
    head = station.info.resources["head"]
    kin = _kinematics(builder, station, "head", ["left_camera", "right_camera"])
    if seen is None:
        # One colour's sigma: the stereo pair's perception of that colour,
        # through a one-colour selector (the exploration diagram's interface).
        perception = builder.AddSystem(StereoPerception([colour_class(colour)], camera, period=1.0 / cam.rate))
        connect_perception(builder, perception, sd, kin)
        seen = builder.AddNamedSystem("sigma_selector", SigmaSelector([colour]))
        only = builder.AddNamedSystem("sigma_colour_index", ConstantVectorSource([0.0]))
        builder.Connect(only.get_output_port(), seen.GetInputPort("colour_index"))
        for port in SIGMA_PORTS:
            builder.Connect(perception.sigma_port(colour, port), seen.GetInputPort(f"{colour}_{port}"))
    saccade = builder.AddSystem(Controller(SaccadeLaw(head.size)))
    builder.Connect(sd.GetOutputPort("head.position_measured"), saccade.GetInputPort("sigma"))
    track = builder.AddSystem(Controller(TrackLaw(head.size, camera, sigma=colour)))
    for side in ("left", "right"):
        builder.Connect(seen.GetOutputPort(f"{side}_blob"), track.GetInputPort(f"{side}_sigma"))
        builder.Connect(kin.GetOutputPort(f"{side}_camera_pose"), track.GetInputPort(f"{side}_camera_pose"))
        builder.Connect(kin.GetOutputPort(f"{side}_camera_jacobian"),
                        track.GetInputPort(f"{side}_camera_jacobian"))
    builder.Connect(seen.GetOutputPort("stereo"), track.GetInputPort("stereo_sigma"))
    cols = tuple(range(head.size))
    composite = builder.AddNamedSystem("c_saccade◁c_track", PrioritizedComposite(
        head.size, [LevelSpec("track", track.law.m, cols), LevelSpec("saccade", saccade.law.m, cols)],
        nullspace_damping=HEAD_NULLSPACE_DAMPING))
    for lv, ctrl in (("track", track), ("saccade", saccade)):
        builder.Connect(ctrl.GetOutputPort("delta_tau"), composite.GetInputPort(f"{lv}_delta_tau"))
        builder.Connect(ctrl.GetOutputPort("task_jacobian"), composite.GetInputPort(f"{lv}_task_jacobian"))
        builder.Connect(ctrl.GetOutputPort("defined"), composite.GetInputPort(f"{lv}_defined"))
    integ = _integrator(builder, station, sd, "head")
    builder.Connect(composite.GetOutputPort("delta_tau"), integ.GetInputPort("delta_tau"))

    policy = builder.AddSystem(SchemaPolicy(SEARCHTRACK, learner, params, learn=learn, seed=seed, name=name))
    split = builder.AddNamedSystem(f"{name}_commands", Demultiplexer(2))
    builder.Connect(policy.GetOutputPort("component_commands"), split.get_input_port())
    p_saccade = _predicate(builder, saccade, settings.saccade, split.get_output_port(0))
    p_track = _predicate(builder, track, settings.track, split.get_output_port(1))
    mux = builder.AddNamedSystem(f"{name}_predicates", Multiplexer(2))
    builder.Connect(p_saccade.GetOutputPort("predicate"), mux.get_input_port(0))
    builder.Connect(p_track.GetOutputPort("predicate"), mux.get_input_port(1))
    builder.Connect(mux.get_output_port(), policy.GetInputPort("predicates"))
    return policy, seen


def grasp_offset(station, side: str) -> np.ndarray:
    """The grasp point in the palm-face frame: the centroid of the fingertips at home, m.

    REACHTOUCH's reach drives this point (not the palm face) to the target, so
    that the fingertips, whose load cells are the touch's sigma, meet the object
    first and around its centre.
    """
    from dexter_drake.resources import get_frame, set_positions

    plant = station.plant
    context = plant.CreateDefaultContext()
    for res in station.info.resources.values():
        set_positions(plant, context, res, HAND_PRESHAPE if res.name.endswith("_hand") else res.home)
    arm = station.info.resources[f"{side}_arm"]
    X_WP = get_frame(plant, arm, "palm").CalcPoseInWorld(context)
    tip = get_frame(plant, arm, TOUCH_POINT).CalcPoseInWorld(context).translation()
    return np.asarray(X_WP.inverse().multiply(tip), dtype=float)


def _add_arm_layer(builder, station, sd, side: str, seen, colour: str, settings: PredicateSettings,
                   enable_reach, enable_touch):
    """c_reach ◁ c_touch on one side: reach on the arm, touch on the hand; returns predicates.

    The touch and the hand's kinematics are set up as in the control layer
    (`dexter_drake.diagrams.control`): its touch parameters (servo stiffness of
    the soft hand), the fingers' closed positions, fingertip Jacobians with
    respect to hand and arm (so reach ◁ touch projects the reach out of the
    fingertip forces), and its reference leads.
    """
    from pydrake.systems.primitives import Demultiplexer, Multiplexer

    from dexter_drake.diagrams import control
    from dexter_drake.resources import ARM_JOINTS, HAND_COUPLERS, HAND_JOINTS
    from dexter_drake.systems.controllers import (Controller, Coupling, FramePoint, LevelSpec,
                                                  PrioritizedComposite, ReachLaw, ReferenceIntegrator,
                                                  ResourceKinematics, TouchLaw)
    from dexter_drake.systems.schema_policy import ApproachReference

    arm, hand = f"{side}_arm", f"{side}_hand"
    res = station.info.resources[arm]
    hres = station.info.resources[hand]
    na, nh = res.size, hres.size
    palm_instance, palm_frame = res.frames["palm"]
    arm_kin = builder.AddNamedSystem(f"{arm}_kinematics", ResourceKinematics(
        station.plant, list(ARM_JOINTS),
        [FramePoint("grasp", palm_frame, palm_instance, tuple(grasp_offset(station, side)))],
        model_instance=arm))
    builder.Connect(sd.GetOutputPort(f"{arm}.position_measured"), arm_kin.GetInputPort("position"))
    tips = [FramePoint(f"tip{i}", f"finger{i}_tip", hand, (0.0, 0.0, 0.006)) for i in (1, 2, 3)]
    hand_kin = builder.AddNamedSystem(f"{hand}_kinematics", ResourceKinematics(
        station.plant, list(HAND_JOINTS), tips, [Coupling(*c) for c in HAND_COUPLERS], model_instance=hand,
        base_joints=list(ARM_JOINTS), base_model_instance=arm))
    builder.Connect(sd.GetOutputPort(f"{hand}.position_measured"), hand_kin.GetInputPort("position"))
    builder.Connect(sd.GetOutputPort(f"{arm}.position_measured"), hand_kin.GetInputPort("base_position"))

    reach = builder.AddSystem(Controller(ReachLaw(na, sigma=f"stereo.{colour}", tau=arm, gains=_reach_gains())))
    shoulder = station.plant.GetFrameByName("dh_base", res.model_instance).CalcPoseInWorld(
        station.plant.CreateDefaultContext()).translation()
    approach = builder.AddSystem(ApproachReference(*REACH_APPROACH, name=f"approach[{side}]",
                                                   shoulder=shoulder, radius=REACH_RADIUS, top=REACH_ON_TOP))
    builder.Connect(seen.GetOutputPort("stereo"), approach.GetInputPort("stereo"))
    builder.Connect(arm_kin.GetOutputPort("grasp_pose"), approach.GetInputPort("palm_pose"))
    builder.Connect(enable_reach, approach.GetInputPort("enable"))
    builder.Connect(approach.GetOutputPort("stereo"), reach.GetInputPort("sigma"))
    builder.Connect(arm_kin.GetOutputPort("grasp_pose"), reach.GetInputPort("hand_pose"))
    builder.Connect(arm_kin.GetOutputPort("grasp_jacobian"), reach.GetInputPort("hand_jacobian"))

    closed = tuple(float(v) for v in hres.position_upper[1:4])
    touch = builder.AddSystem(Controller(TouchLaw(
        nh, closing_joints=[1, 2, 3], sigma=f"fingertips.{side}", tau=f"{hand}+{arm}" if TOUCH_MOVES_ARM else hand,
        n_base=na, closed=closed, drive_base=TOUCH_MOVES_ARM, base_weight=TOUCH_ARM_WEIGHT,
        params=control.touch_parameters(hand, arm if TOUCH_MOVES_ARM else None))))
    builder.Connect(sd.GetOutputPort(f"{hand}.fingertip_forces"), touch.GetInputPort("sigma"))
    builder.Connect(sd.GetOutputPort(f"{hand}.position_measured"), touch.GetInputPort("position"))
    for i in (1, 2, 3):
        builder.Connect(hand_kin.GetOutputPort(f"tip{i}_jacobian"), touch.GetInputPort(f"tip{i}_jacobian"))
        builder.Connect(hand_kin.GetOutputPort(f"tip{i}_base_jacobian"),
                        touch.GetInputPort(f"tip{i}_base_jacobian"))

    hand_cols = tuple(range(na, na + nh))
    composite = builder.AddNamedSystem(f"c_reach◁c_touch[{side}]", PrioritizedComposite(
        na + nh, [LevelSpec("touch", 3, (*hand_cols, *range(na)), touch.law.n),
                  LevelSpec("reach", 3, tuple(range(na)))], REACH_TOUCH_RATIO))
    for lv, ctrl in (("touch", touch), ("reach", reach)):
        builder.Connect(ctrl.GetOutputPort("delta_tau"), composite.GetInputPort(f"{lv}_delta_tau"))
        builder.Connect(ctrl.GetOutputPort("task_jacobian"), composite.GetInputPort(f"{lv}_task_jacobian"))
        builder.Connect(ctrl.GetOutputPort("defined"), composite.GetInputPort(f"{lv}_defined"))
    split = builder.AddNamedSystem(f"{side}_split_delta", Demultiplexer([na, nh]))
    builder.Connect(composite.GetOutputPort("delta_tau"), split.get_input_port())
    for k, r in enumerate((arm, hand)):
        rr = station.info.resources[r]
        integ = builder.AddNamedSystem(f"{r}_reference", ReferenceIntegrator(
            rr.size, lower=rr.position_lower, upper=rr.position_upper,
            max_lead=control.HAND_MAX_LEAD if r == hand else control.ARM_MAX_LEAD))
        builder.Connect(sd.GetOutputPort(f"{r}.position_measured"), integ.GetInputPort("position_measured"))
        builder.Connect(integ.GetOutputPort("position"), sd.GetInputPort(f"{r}.position"))
        builder.Connect(split.get_output_port(k), integ.GetInputPort("delta_tau"))
    p_reach = _predicate(builder, reach, settings.reach, enable_reach)
    p_touch = _predicate(builder, touch, settings.touch, enable_touch)
    mux = builder.AddNamedSystem(f"{side}_predicates", Multiplexer(2))
    builder.Connect(p_reach.GetOutputPort("predicate"), mux.get_input_port(0))
    builder.Connect(p_touch.GetOutputPort("predicate"), mux.get_input_port(1))
    return mux.get_output_port()


def make_schema_station(scenario, schema: str, colour: str, learner=None, params=None, *,
                        learn: bool = False, seed: int = 0, sub_learners: dict | None = None,
                        settings: PredicateSettings | None = None, meshcat=None) -> SchemaStation:
    """Builds the station with `schema` (SEARCHTRACK or REACHTOUCH) of `colour` wired on.

    Args:
        scenario: a validated Scenario.
        schema: "SEARCHTRACK" or "REACHTOUCH".
        colour: the colour class of its visual sigma.
        learner: the top-level policy's learner (None: from scratch).
        params: LearningParams of the top-level policy.
        learn: the top-level policy learns (Q updates in its events).
        seed: seed of the top-level policy's draws.
        sub_learners: {"SEARCHTRACK": Learner} for REACHTOUCH's sub-schema
            (default: the shipped SEARCHTRACK policy); sub-schemas run greedily.
        settings: the controllers' quiescence detectors.
        meshcat: optional Meshcat for the station.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, Multiplexer

    from dexter_drake.diagrams.station import make_station
    from dexter_drake.schema import REACHTOUCH, get_schema
    from dexter_drake.systems.schema_policy import ArmBinding

    spec = get_schema(schema)
    settings = settings or PredicateSettings.default()
    station = make_station(scenario, meshcat)
    builder = DiagramBuilder()
    sd = builder.AddSystem(station.diagram)
    binding = None
    subs = {}
    if spec.name == "SEARCHTRACK":
        policy, seen = _add_searchtrack(builder, station, sd, colour, settings, learner, params,
                                        learn=learn, seed=seed)
        for res in ("left_arm", "right_arm", "left_hand", "right_hand"):
            hold = builder.AddNamedSystem(f"{res}_hold", ConstantVectorSource(station.info.resources[res].home))
            builder.Connect(hold.get_output_port(), sd.GetInputPort(f"{res}.position"))
    else:
        st_learner = (sub_learners or {}).get("SEARCHTRACK")
        if st_learner is None:
            from dexter_drake.policy_io import load_shipped_policy

            st_learner = load_shipped_policy("SEARCHTRACK").learner
        st, seen = _add_searchtrack(builder, station, sd, colour, settings, st_learner, None,
                                    learn=False, seed=seed, name="SEARCHTRACK")
        subs["SEARCHTRACK"] = st
        policy = builder.AddSystem(SchemaPolicy(REACHTOUCH, learner, params, learn=learn, seed=seed))
        plant = station.plant
        context = plant.CreateDefaultContext()
        shoulders = {a: plant.GetFrameByName("dh_base", station.info.resources[a].model_instance)
                     .CalcPoseInWorld(context).translation() for a in ("left_arm", "right_arm")}
        binding = builder.AddSystem(ArmBinding(shoulders, REACH_RADIUS))
        builder.Connect(policy.GetOutputPort("component_commands"), binding.GetInputPort("commands"))
        builder.Connect(seen.GetOutputPort("stereo"), binding.GetInputPort("stereo"))
        split = builder.AddNamedSystem("REACHTOUCH_commands", Demultiplexer(3))
        builder.Connect(policy.GetOutputPort("component_commands"), split.get_input_port())
        builder.Connect(split.get_output_port(0), st.GetInputPort("run"))
        enables = builder.AddNamedSystem("arm_enables", Demultiplexer(4))
        builder.Connect(binding.GetOutputPort("enables"), enables.get_input_port())
        for k, side in enumerate(("left", "right")):
            preds = _add_arm_layer(builder, station, sd, side, seen, colour, settings,
                                   enables.get_output_port(2 * k), enables.get_output_port(2 * k + 1))
            builder.Connect(preds, binding.GetInputPort(f"{side}_predicates"))
        rt_preds = builder.AddNamedSystem("REACHTOUCH_predicates", Multiplexer([1, 2]))
        builder.Connect(st.GetOutputPort("predicate"), rt_preds.get_input_port(0))
        builder.Connect(binding.GetOutputPort("predicates"), rt_preds.get_input_port(1))
        builder.Connect(rt_preds.get_output_port(), policy.GetInputPort("predicates"))
    builder.ExportInput(policy.GetInputPort("run"), "run")
    for port in ("predicate", "outcome", "mmi_reward", "action"):
        builder.ExportOutput(policy.GetOutputPort(port), f"{spec.name.lower()}.{port}")
    builder.ExportOutput(sd.GetOutputPort("object_poses"), "object_poses")
    diagram = builder.Build()
    diagram.set_name(f"{spec.name}({colour})")
    return SchemaStation(diagram=diagram, station=station, policy=policy, sub_policies=subs,
                         perception=seen, binding=binding, colour=colour)


# ---------------------------------------------------------------------------
# Executions and learning on the simulated robot.

PURPOSE_PLACEMENT = 11  # rng_stream purpose of start poses and placements

#: Head poses from which SEARCHTRACK starts in learning (pan, tilt ranges, rad):
#: the whole range the head allows, so the stimulus is in view or not.
HEAD_START = ((-1.2, 1.2), (-0.6, 0.4))

#: Share of REACHTOUCH learning episodes that start with the head looking at the
#: target (`gaze_at`); the others start from a random head pose over HEAD_START,
#: where the target is rarely in view. Fig. 2's (XXX) -> c_reach ◁ c_touch is the
#: better first action only if the target is often in view at the start; from
#: random poses alone (the second session's 80 episodes: never in view) SEARCHTRACK
#: first wins, and from the home gaze in half the episodes (the first reach found
#: the target in 37 % of them; perception misses 1 placement in 8 from the home
#: gaze) the fourth session's two runs tied it with c_reach (docs/schemas.md).
#: 0.75 is the share of the test double the learner was validated on
#: (tests/schema_doubles.py).
REACHTOUCH_START_IN_VIEW = 0.75


@dataclasses.dataclass
class RobotLearning:
    """What `learn_on_robot` produced."""

    learner: object
    curve: list[float]
    transitions: list[Transition]
    results: list[ExecutionResult]
    scenario: str


def _scenario(name_or_path, schema: str):
    from dexter_drake.scenario import resolve_scenario

    default = "table" if schema == "SEARCHTRACK" else "station"
    return resolve_scenario(name_or_path or default), str(name_or_path or default)


def random_head(seed: int, episode: int) -> list[float]:
    """A seeded random head pose (pan, tilt; rad) over `HEAD_START`."""
    from dexter_drake.qlearning import rng_stream

    rng = rng_stream(seed, episode, 0, PURPOSE_PLACEMENT)
    return [rng.uniform(*HEAD_START[0]), rng.uniform(*HEAD_START[1])]


def gaze_at(ss: "SchemaStation", context, point, start, iterations: int = 6) -> list[float]:
    """The head pose (pan, tilt; rad) that centres `point` (m, world) in the two
    cameras on average: Gauss-Newton from `start` on the camera frames' forward
    kinematics (no rendering), within the head's joint limits.

    Leaves the head at the result in `context` (root). Used to start REACHTOUCH
    learning episodes with the target in view; the camera frames ("left_camera",
    "right_camera") follow Drake's convention (+z along the optical axis).
    """
    plant = ss.station.plant
    pc = plant.GetMyContextFromRoot(context)
    target = np.asarray(point, float)

    def offset(q):
        ss.set_positions(context, "head", q)
        e = np.zeros(2)
        for side in ("left", "right"):
            X = plant.GetFrameByName(f"{side}_camera").CalcPoseInWorld(pc)
            d = X.inverse().multiply(target)
            e += 0.5 * np.array([d[0] / d[2], d[1] / d[2]])  # tangent of the angle off the axis
        return e

    res = ss.station.info.resources["head"]
    lo, hi = np.asarray(res.position_lower[:2], float), np.asarray(res.position_upper[:2], float)
    q = np.asarray(start, float).copy()
    for _ in range(iterations):
        e = offset(q)
        jac = np.column_stack([(offset(q + h) - e) / 1e-4 for h in np.eye(2) * 1e-4])
        q = np.clip(q - np.linalg.lstsq(jac, e, rcond=None)[0], lo, hi)
    ss.set_positions(context, "head", q)
    return [float(v) for v in q]


def reachtouch_start_in_view(seed: int, episode: int) -> bool:
    """Does REACHTOUCH learning episode `episode` start looking at the target?
    (True in a share `REACHTOUCH_START_IN_VIEW` of episodes, seeded.)"""
    from dexter_drake.qlearning import rng_stream

    return bool(rng_stream(seed, episode, 2, PURPOSE_PLACEMENT).random() < REACHTOUCH_START_IN_VIEW)


def prepare_start(ss: SchemaStation, context, seed: int, episode: int, *, head=None, placement=None) -> None:
    """Puts the robot at its start: home posture, preshaped hands, and for learning
    SEARCHTRACK a random head pose; for REACHTOUCH the target object at `placement`."""
    for name, res in ss.station.info.resources.items():
        q = HAND_PRESHAPE if name.endswith("_hand") and ss.policy.spec.name == "REACHTOUCH" else res.home
        ss.set_positions(context, name, q)
    if head is None and ss.policy.spec.name == "SEARCHTRACK":
        head = random_head(seed, episode)
    if head is not None:
        ss.set_positions(context, "head", head)
    if placement is not None:
        name = next(o.name for o in ss.station.info.scenario.objects
                    if o.colour == ss.colour and o.shape == "ball")
        ss.set_object_position(context, name, placement)


def _fresh_simulator(ss: SchemaStation, learner=None):
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(ss.diagram)
    simulator.set_target_realtime_rate(0.0)
    context = simulator.get_mutable_context()
    if learner is not None:
        ss.policy.set_learner(ss.policy.GetMyMutableContextFromRoot(context), learner)
    return simulator, context


class RobotSchemaRunner:
    """Runs greedy executions of a learned schema on the simulated station.

    The diagram is built once; each `run` starts from a fresh Context (home
    posture, the given head pose and placement) so runs are independent and
    reproducible.

    Args:
        policy: a `dexter_drake.policy_io.SchemaPolicy`.
        colour: the colour class of the schema's sigma.
        scenario: a shipped scenario name or a YAML path (default: table for
            SEARCHTRACK, station for REACHTOUCH).
        sub_learners: learners of sub-schemas (default: shipped policies).
        meshcat: optional Meshcat (for recordings).
    """

    def __init__(self, policy, colour: str, scenario=None, *, sub_learners=None, meshcat=None):
        self.policy = policy
        self.colour = colour
        sc, self.scenario = _scenario(scenario, policy.spec.name)
        self.meshcat = meshcat
        self.station = make_schema_station(sc, policy.spec.name, colour, policy.learner, policy.params,
                                           sub_learners=sub_learners, meshcat=meshcat)

    def run(self, *, seed: int = 0, head=None, placement=None) -> ExecutionResult:
        """One execution from a fresh start; the features are read just before it."""
        ss = self.station
        simulator, context = _fresh_simulator(ss)
        prepare_start(ss, context, seed, 1, head=head, placement=placement)
        simulator.Initialize()
        features = _features_before_start(ss, simulator)
        executor = SchemaExecutor(simulator, ss.policy, ss.diagram.GetInputPort("run"))
        wall = time.perf_counter()
        result = executor.run(f"{self.policy.spec.name}({self.colour})", 1,
                              arm=lambda: ss.arm(simulator.get_context()), features=features)
        result.wall_s = time.perf_counter() - wall
        self.last_simulator = simulator
        return result


def run_on_robot(policy, colour: str, scenario=None, *, seed: int = 0, record: str | None = None,
                 head=None, placement=None) -> ExecutionResult:
    """Runs one greedy execution of a learned schema on the simulated station.

    Args:
        policy: a `dexter_drake.policy_io.SchemaPolicy`.
        colour: the colour class of the schema's sigma.
        scenario: a shipped scenario name or a YAML path.
        seed: seed of the start pose (SEARCHTRACK: a random head pose).
        record: write a Meshcat HTML replay here.
        head: a head pose (pan, tilt; rad) instead of the seeded one.
        placement: where to put the target ball (m, world), if any.
    """
    meshcat = None
    if record:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
    runner = RobotSchemaRunner(policy, colour, scenario, meshcat=meshcat)
    if meshcat is not None:
        meshcat.StartRecording()
    result = runner.run(seed=seed, head=head, placement=placement)
    if meshcat is not None:
        from dexter_drake.atomic_io import write_text

        meshcat.StopRecording()
        meshcat.PublishRecording()
        write_text(record, meshcat.StaticHtml())
    return result


def _features_before_start(ss: SchemaStation, simulator) -> list[float]:
    """f on sigma just before the schema starts: the robot rests for one camera
    period first, so perception has seen the scene ([] if the stimulus is not in view)."""
    executor = SchemaExecutor(simulator, ss.policy, ss.diagram.GetInputPort("run"))
    executor.stop()
    period = 1.0 / ss.station.info.scenario.cameras.rate
    simulator.AdvanceTo(simulator.get_context().get_time() + 1.5 * period)
    return ss.features(simulator.get_context())


def learn_on_robot(spec, colour: str, scenario, episodes: int, seed: int, params, *,
                   progress: bool = False) -> RobotLearning:
    """Q-learning with the MMI on the simulated station, the updates in Drake events.

    Each episode starts from a fresh Context (the learner carried over into
    its abstract state) with a seeded random start (SEARCHTRACK: head pose;
    REACHTOUCH: the target's placement on the table, and the head looking at it
    in a share `REACHTOUCH_START_IN_VIEW` of episodes, else a random head pose),
    and runs one execution.
    """
    import sys

    from dexter_drake.schema_learning import new_learner

    sc, scenario_name = _scenario(scenario, spec.name)
    ss = make_schema_station(sc, spec.name, colour, None, params, learn=True, seed=seed)
    learner = new_learner(spec, params)
    curve, transitions, results = [], [], []
    for episode in range(1, episodes + 1):
        simulator, context = _fresh_simulator(ss, learner)
        placement = head = None
        in_view = False
        if spec.name == "REACHTOUCH":
            # The ball in view in some starts, out of view in others, so the learner
            # meets both Fig. 2's (X0-) and its (X--), where SEARCHTRACK is the action.
            placement = random_placement(ss, seed, episode)
            in_view = reachtouch_start_in_view(seed, episode)
            head = None if in_view else random_head(seed, episode)
        prepare_start(ss, context, seed, episode, head=head, placement=placement)
        if in_view:
            gaze_at(ss, context, placement, ss.station.info.resources["head"].home[:2])
        simulator.Initialize()
        executor = SchemaExecutor(simulator, ss.policy, ss.diagram.GetInputPort("run"))
        result = executor.run(f"{spec.name}({colour})", episode, arm=lambda: ss.arm(simulator.get_context()))
        learner = ss.policy.learner(ss.policy.GetMyContextFromRoot(context))
        curve.append(result.mmi_reward)
        transitions += result.transitions
        results.append(result)
        line = (f"{spec.name}({colour}) episode {episode}/{episodes}: {result.outcome.value:9s} "
                f"mean MMI {np.mean(curve):.2f}")
        if progress:
            print(f"\r{line}", end="", file=sys.stderr, flush=True)
        elif episode % 10 == 0 or episode == episodes:
            print(line, file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    return RobotLearning(learner.copy(), curve, transitions, results, scenario_name)


#: Where REACHTOUCH targets are placed in learning (x, y ranges on the table, m).
PLACEMENT_RANGE = ((0.40, 0.62), (-0.35, 0.35))


def random_placement(ss: SchemaStation, seed: int, episode: int) -> list[float]:
    """A seeded random ball placement on the table (resting on its top face)."""
    from dexter_drake.qlearning import rng_stream

    rng = rng_stream(seed, episode, 1, PURPOSE_PLACEMENT)
    ball = next(o for o in ss.station.info.scenario.objects if o.colour == ss.colour and o.shape == "ball")
    table = next(o for o in ss.station.info.scenario.objects if o.shape == "table")
    radius = ball.size[0] if ball.size else 0.04
    return [rng.uniform(*PLACEMENT_RANGE[0]), rng.uniform(*PLACEMENT_RANGE[1]), table.position[2] + radius]
