"""The schemas on the station: SEARCHTRACK and REACHTOUCH wired onto the control layers.

`make_schema_station(scenario, schema, colour, ...)` builds the station, the
head layer (`diagrams.control.add_head_layer`) and, for REACHTOUCH, a limb
layer per side (`add_limb_layer`), all from the scenario's `control:` block,
and the schema policies that drive their `enable` inputs. The same public
pieces (`add_searchtrack_schema`, `add_reachtouch_schema`) compose the
exploration diagram (diagrams/exploration.py). Running executions and
learning on this station is the protocol in diagrams/schema_runs.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, Multiplexer

from dexter_drake import perception as P
from dexter_drake.policy_io import load_shipped_policy
from dexter_drake.diagrams.control import (HeadLayer, LimbLayer, add_perception, add_station_head_layer,
                                           add_station_limb_layer)
from dexter_drake.diagrams.station import make_station
from dexter_drake.schema import REACHTOUCH, SEARCHTRACK, get_schema
from dexter_drake.systems.perception import SIGMA_PORTS
from dexter_drake.systems.robot_world import SigmaSelector
from dexter_drake.systems.schema_policy import ArmBinding, SchemaPolicy

#: The arms' resources and the hands they carry.
ARMS = ("left_arm", "right_arm")
LIMBS = ("left_arm", "right_arm", "left_hand", "right_hand")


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
        head: the head layer (diagrams.control.HeadLayer).
        limbs: side -> limb layer (REACHTOUCH; empty for SEARCHTRACK).
    """

    diagram: object
    station: object
    policy: SchemaPolicy
    sub_policies: dict
    perception: object
    binding: object
    colour: str
    head: HeadLayer = None
    limbs: dict = dataclasses.field(default_factory=dict)

    def features(self, context) -> list[float]:
        """The paper's f on sigma now: f_s = [u, v, u_dot, v_dot, gamma_u] (left image) for
        SEARCHTRACK, f_r = [x, y, z, x_dot, y_dot, z_dot, gamma_x] for REACHTOUCH; [] if the
        stimulus is not in view."""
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
        self.station.set_positions(context, resource, q)

    def set_object_position(self, context, name: str, position) -> None:
        """Places a ball at rest at `position` (m, world; root context)."""
        self.station.set_object_position(context, name, position)

    def park_object(self, context, name: str) -> None:
        """Puts a ball out of every camera's view (root context)."""
        self.station.park_object(context, name)

    def arm(self, context) -> str:
        """The arm REACHTOUCH bound ("" if none, or for SEARCHTRACK)."""
        if self.binding is None:
            return ""
        return self.binding.bound_arm(self.binding.GetMyContextFromRoot(context))


@dataclasses.dataclass
class SearchTrack:
    """SEARCHTRACK on the head layer: its policy and the layer (handles)."""

    policy: SchemaPolicy
    head: HeadLayer


def add_searchtrack_schema(builder, station, station_system, sigma, colour: str, learner, params, *,
                           learn: bool, seed: int, name: str = "SEARCHTRACK") -> SearchTrack:
    """The head layer with one track on `sigma` (a system with `left_blob`, `right_blob`,
    `stereo` outputs, e.g. a SigmaSelector) of `colour` (a colour class, or "selected"
    for the exploration's selector), and SEARCHTRACK's policy driving
    c_saccade (command 0) and c_track (command 1) and reading their predicates."""
    head = add_station_head_layer(builder, station, station_system, ["track"], colour=colour)
    head.connect_track_sigma(builder, "track", *(sigma.GetOutputPort(p) for p in SIGMA_PORTS))
    policy = builder.AddSystem(SchemaPolicy(SEARCHTRACK, learner, params, learn=learn, seed=seed, name=name,
                                            period=station.info.scenario.control.head.period))
    split = builder.AddNamedSystem(f"{name}_commands", Demultiplexer(2))
    builder.Connect(policy.GetOutputPort("component_commands"), split.get_input_port())
    head.connect_enable(builder, "saccade", split.get_output_port(0))
    head.connect_enable(builder, "track", split.get_output_port(1))
    mux = builder.AddNamedSystem(f"{name}_predicates", Multiplexer(2))
    builder.Connect(head.predicates["saccade"].GetOutputPort("predicate"), mux.get_input_port(0))
    builder.Connect(head.predicates["track"].GetOutputPort("predicate"), mux.get_input_port(1))
    builder.Connect(mux.get_output_port(), policy.GetInputPort("predicates"))
    return SearchTrack(policy, head)


@dataclasses.dataclass
class ReachTouch:
    """REACHTOUCH on both limb layers: its policy, the arm binding, the layers and the
    SEARCHTRACK run command it issues (component 0)."""

    policy: SchemaPolicy
    binding: ArmBinding
    limbs: dict
    searchtrack_run: object


def add_reachtouch_schema(builder, station, station_system, sigma, colour: str, searchtrack: SearchTrack,
                          learner, params, *, learn: bool, seed: int) -> ReachTouch:
    """A limb layer per side on `sigma`'s stereo output, and REACHTOUCH's policy: its first
    component runs `searchtrack` (the caller connects `searchtrack_run`), the other two
    c_reach and c_touch of the arm the ArmBinding chooses."""
    control = station.info.scenario.control.arm
    policy = builder.AddSystem(SchemaPolicy(REACHTOUCH, learner, params, learn=learn, seed=seed,
                                            period=control.period))
    plant = station.plant
    context = plant.CreateDefaultContext()
    shoulders = {a: plant.GetFrameByName("dh_base", station.info.resources[a].model_instance)
                 .CalcPoseInWorld(context).translation() for a in ARMS}
    binding = builder.AddSystem(ArmBinding(shoulders, control.approach.reach_radius, period=control.period))
    builder.Connect(policy.GetOutputPort("component_commands"), binding.GetInputPort("commands"))
    builder.Connect(sigma.GetOutputPort("stereo"), binding.GetInputPort("stereo"))
    split = builder.AddNamedSystem("REACHTOUCH_commands", Demultiplexer(3))
    builder.Connect(policy.GetOutputPort("component_commands"), split.get_input_port())
    enables = builder.AddNamedSystem("arm_enables", Demultiplexer(4))
    builder.Connect(binding.GetOutputPort("enables"), enables.get_input_port())
    limbs: dict[str, LimbLayer] = {}
    for k, side in enumerate(("left", "right")):
        limb = add_station_limb_layer(builder, station, station_system, side, ["reach"], colour=colour)
        limb.connect_reach_sigma(builder, "reach", sigma.GetOutputPort("stereo"))
        limb.connect_enable(builder, "reach", enables.get_output_port(2 * k))
        limb.connect_enable(builder, "touch", enables.get_output_port(2 * k + 1))
        mux = builder.AddNamedSystem(f"{side}_predicates", Multiplexer(2))
        builder.Connect(limb.predicates["reach"].GetOutputPort("predicate"), mux.get_input_port(0))
        builder.Connect(limb.predicates["touch"].GetOutputPort("predicate"), mux.get_input_port(1))
        builder.Connect(mux.get_output_port(), binding.GetInputPort(f"{side}_predicates"))
        limbs[side] = limb
    preds = builder.AddNamedSystem("REACHTOUCH_predicates", Multiplexer([1, 2]))
    builder.Connect(searchtrack.policy.GetOutputPort("predicate"), preds.get_input_port(0))
    builder.Connect(binding.GetOutputPort("predicates"), preds.get_input_port(1))
    builder.Connect(preds.get_output_port(), policy.GetInputPort("predicates"))
    return ReachTouch(policy, binding, limbs, split.get_output_port(0))


def hold_limbs(builder, station, station_system) -> None:
    """Holds both arms and hands at home (no limb layer drives them)."""
    for res in LIMBS:
        hold = builder.AddNamedSystem(f"{res}_hold", ConstantVectorSource(station.info.resources[res].home))
        builder.Connect(hold.get_output_port(), station_system.GetInputPort(f"{res}.position"))


def make_schema_station(scenario, schema: str, colour: str, learner=None, params=None, *,
                        learn: bool = False, seed: int = 0, sub_learners: dict | None = None,
                        meshcat=None) -> SchemaStation:
    """Builds the station with `schema` (SEARCHTRACK or REACHTOUCH) of `colour` wired on.

    Args:
        scenario: a validated Scenario (its `control:` block sets the layers' rates and gains).
        schema: "SEARCHTRACK" or "REACHTOUCH".
        colour: the colour class of its visual sigma.
        learner: the top-level policy's learner (None: from scratch).
        params: LearningParams of the top-level policy.
        learn: the top-level policy learns (Q updates in its events).
        seed: seed of the top-level policy's draws.
        sub_learners: {"SEARCHTRACK": Learner} for REACHTOUCH's sub-schema
            (default: the shipped SEARCHTRACK policy); sub-schemas run greedily.
        meshcat: optional Meshcat for the station.
    """
    spec = get_schema(schema)
    station = make_station(scenario, meshcat)
    builder = DiagramBuilder()
    sd = builder.AddSystem(station.diagram)
    # One colour's sigma: the stereo pair's perception of that colour, through a
    # one-colour selector (the exploration diagram's interface).
    seen = builder.AddNamedSystem("sigma_selector", SigmaSelector([colour]))
    only = builder.AddNamedSystem("sigma_colour_index", ConstantVectorSource([0.0]))
    builder.Connect(only.get_output_port(), seen.GetInputPort("colour_index"))
    binding = None
    subs, limbs = {}, {}
    if spec.name == "SEARCHTRACK":
        st = add_searchtrack_schema(builder, station, sd, seen, colour, learner, params, learn=learn, seed=seed)
        policy = st.policy
        hold_limbs(builder, station, sd)
    else:
        st_learner = (sub_learners or {}).get("SEARCHTRACK")
        if st_learner is None:
            st_learner = load_shipped_policy("SEARCHTRACK").learner
        st = add_searchtrack_schema(builder, station, sd, seen, colour, st_learner, None, learn=False, seed=seed)
        subs["SEARCHTRACK"] = st.policy
        rt = add_reachtouch_schema(builder, station, sd, seen, colour, st, learner, params, learn=learn, seed=seed)
        builder.Connect(rt.searchtrack_run, st.policy.GetInputPort("run"))
        policy, binding, limbs = rt.policy, rt.binding, rt.limbs
    perception = add_perception(builder, station, sd, [colour], st.head.kinematics)
    for port in SIGMA_PORTS:
        builder.Connect(perception.sigma_port(colour, port), seen.GetInputPort(f"{colour}_{port}"))
    builder.ExportInput(policy.GetInputPort("run"), "run")
    for port in ("predicate", "outcome", "mmi_reward", "action"):
        builder.ExportOutput(policy.GetOutputPort(port), f"{spec.name.lower()}.{port}")
    builder.ExportOutput(sd.GetOutputPort("object_poses"), "object_poses")
    diagram = builder.Build()
    diagram.set_name(f"{spec.name}({colour})")
    return SchemaStation(diagram=diagram, station=station, policy=policy, sub_policies=subs,
                         perception=seen, binding=binding, colour=colour, head=st.head, limbs=limbs)
