"""Scenarios as data: the robot's layout, the scene's objects, the behaviours explored.

A scenario is a YAML file loaded into these dataclasses with Drake's typed YAML
loader (`dexter_drake.typed_yaml.load_typed`) and then checked for meaning
(`validate`). Every error is a `ConfigError` naming the file and the field.

Frames and units: world frame, x forward from the robot, z up, metres, radians,
seconds. Action counts (`appears_after`, `after`) are numbers of actions taken
by the model exploration program before the event applies.
"""

# No `from __future__ import annotations`: Drake's typed YAML loader reads
# dataclass field types at run time.
import dataclasses
import math
import re
from importlib import resources
from pathlib import Path

from dexter_drake.colours import COLOURS
from dexter_drake.control_config import ControlConfig, validate_control
from dexter_drake.errors import ConfigError
from dexter_drake.typed_yaml import load_typed

SHAPES = ("ball", "table")
SCHEMAS = ("SEARCHTRACK", "REACHTOUCH")
_BEHAVIOUR = re.compile(r"^\s*([A-Z]+)\s*\(\s*([a-z]+)\s*\)\s*$")

#: A scenario or experiment name becomes an output folder's name, so it is a name, never a
#: path: ASCII letters, digits, "_", "-" and "." (not first), at most NAME_MAX_LENGTH long.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
NAME_MAX_LENGTH = 64

#: Physically meaningful bounds (SI units). Dexter's workspace is a few metres across; the
#: bounds are generous, and exist so that no product or square of them overflows a float.
MAX_DISTANCE_M = 100.0  # positions, offsets
MAX_SIZE_M = 10.0  # object sizes, layout lengths
MAX_MASS_KG = 1000.0
MAX_RELOCATION_M2 = 1.0  # relocation variance per axis (or its spread, m, squared)
MAX_IMAGE_PX = 8192
MAX_RATE_HZ = 1000.0
MAX_COUNT = 10 ** 9  # action counts (appears_after, after, hold)
MAX_TIME_CONSTANT = 1e6  # executions
MAX_NOISE_Z = 10.0  # standard deviations (a one-sided p of 1e-23: beyond it nothing is ever quiescent)


def check_name(name: str, source: str, field: str = "name") -> str:
    """Returns `name` if it is a safe name (see NAME_PATTERN); ConfigError naming the source."""
    if not isinstance(name, str) or not name:
        raise ConfigError(source, field, "must not be empty")
    if len(name) > NAME_MAX_LENGTH:
        raise ConfigError(source, field, f"longer than {NAME_MAX_LENGTH} characters ({len(name)})")
    if not NAME_PATTERN.fullmatch(name):
        shown = name.encode("unicode_escape").decode("ascii")
        raise ConfigError(source, field, f"{shown!r} is not a name: use ASCII letters, digits, '_', "
                                         "'-' and '.' (not first); it names an output folder")
    return name


@dataclasses.dataclass
class Displacement:
    """A one-off move of an object's nominal position (paper, experiment 3).

    Attributes:
        after: number of actions taken before the move applies.
        offset: added to the nominal position, m (world frame).
    """

    after: int = 0
    offset: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclasses.dataclass
class SceneObject:
    """An object in the scene: the green table or a coloured ball.

    Attributes:
        name: unique name, e.g. "red_ball".
        colour: a colour class of `dexter_drake.colours` ("red", "yellow", ...).
        shape: "ball" (a free body) or "table" (welded to the world).
        position: nominal position, m: a ball's centre, or the centre of the
            table's top face.
        size: ball: [radius]; table: [length_x, width_y, thickness_z], m.
        mass: kg (balls only).
        relocation_variance: variance of the relocation of the object about its
            nominal position after each action, per horizontal axis, m^2 (see
            docs/interpretation.md for how the paper's "0.01m" is read).
        relocation_units: how `relocation_variance` is read: "m2" (a variance,
            m^2 per axis) or "m" (the paper's "variances of 0.01m ...": a
            spread in metres, i.e. a standard deviation per axis); see
            `dexter_drake.sampled_world.relocation_variance_m2`.
        appears_after: number of actions before the object is placed (0: from
            the start).
        displacements: moves of the nominal position during a trial.
        relocation_law: how the relocation is drawn: "gaussian" (variance
            `relocation_variance` per axis) or "uniform" (uniform over
            +-`relocation_extent` about the nominal position, whatever the
            variance: the noisy-TV object, redrawn over the whole table).
        relocation_extent: the uniform law's half-widths [x, y], m.
        drift: added to the nominal position per action taken, [x, y, z] m
            per action (a non-stationary object; empty: none).
    """

    name: str = ""
    colour: str = ""
    shape: str = "ball"
    position: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    size: list[float] = dataclasses.field(default_factory=list)
    mass: float = 0.1
    relocation_variance: float = 0.0
    relocation_units: str = "m2"
    appears_after: int = 0
    displacements: list[Displacement] = dataclasses.field(default_factory=list)
    relocation_law: str = "gaussian"
    relocation_extent: list[float] = dataclasses.field(default_factory=list)
    drift: list[float] = dataclasses.field(default_factory=list)


#: The relocation laws of `SceneObject.relocation_law`.
RELOCATION_LAWS = ("gaussian", "uniform")


@dataclasses.dataclass
class Layout:
    """Dexter's layout: estimates (dexter_parameters.md, "E"), so parameters here.

    Attributes:
        torso_position: world position of the torso's base centre on the floor, m.
        shoulder_spacing: distance between the two shoulder centres, m.
        shoulder_height: height of the shoulder centres above the floor, m.
        pan_above_shoulders: pan-axis height above the shoulder line, m.
        tilt_above_pan: tilt-axis height above the pan base, m.
        camera_baseline: distance between the two camera centres, m.
    """

    torso_position: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    shoulder_spacing: float = 0.80
    shoulder_height: float = 1.10
    pan_above_shoulders: float = 0.30
    tilt_above_pan: float = 0.10
    camera_baseline: float = 0.22


@dataclasses.dataclass
class Cameras:
    """The BiSight head's two RGB-D cameras.

    Attributes:
        width, height: image size, pixels.
        fov_y: vertical field of view, rad.
        rate: image rate, Hz.
        near, far: clipping and depth range, m.
        sample_depth: sample the depth images at `rate` like the colour
            images (true), or render them only when a consumer reads them
            (false: saves a render per camera frame when nothing uses depth;
            the paper's perception uses colour only).
        render_on_demand: in the exploration diagram, render the colour
            images only when perception reads them, and let perception read
            them only while its output is used (`robot_world.perception_needed`);
            false samples both cameras at `rate` throughout, as the schema
            station does (docs/closing_the_loop.md, "A robot trial in minutes").
        settle_frames: in the exploration diagram, camera frames of a new scene
            (after each action's scene change) that perception segments before the
            context is read: 2, so the velocity filters see two frames of the
            scene at rest and measure its velocity (docs/closing_the_loop.md,
            "The settle").
        settle_gap_frames: camera frames at the start of that settle in which
            perception does not look (`robot_world.perception_needed`), so its
            velocity filters restart on the new scene instead of differencing
            across the scene change (0: it looks throughout).
    """

    width: int = 320
    height: int = 240
    fov_y: float = 0.9
    rate: float = 10.0
    near: float = 0.05
    far: float = 5.0
    sample_depth: bool = True
    render_on_demand: bool = True
    settle_frames: int = 2
    settle_gap_frames: int = 1


@dataclasses.dataclass
class Exploration:
    """Parameters of the model exploration program (paper, Sec. IV-A).

    Attributes:
        epsilon: epsilon-greedy exploration rate (paper: 0.05).
        rho: cost of each non-NOOP action (paper: 0.05).
        epsilon_m: model-variance quiescence threshold (paper: 0.1).
        learning_rate: Q-learning step size alpha (not given in the paper;
            0.5, chosen by the multi-seed ablation in docs/interpretation.md).
        discount: Q-learning discount gamma (not given in the paper; 0: the
            reward is non-stationary and the paper wants greedy information
            gathering, Sec. III-A).
        reward: intrinsic reward name (dexter_drake.intrinsic_reward; "r_aff").
        reward_options: the reward family's options, e.g. {beta: 2.0} for
            "count" (docs/rewards.md).
        normalisation: what |Sigma-dot| is divided by: "running_max" (the
            paper's sentence read literally), "running_max_data", "per_model" or
            "none" (dexter_drake.exploration); "none" with the log-trace
            magnitude was chosen on the tuning seeds (docs/interpretation.md).
        surprise: how a perceived context turns a quiescent model's predicate
            back to 0: "likelihood" (its p-value under the model is below
            surprise_alpha), "change" or "none" (docs/interpretation.md).
        surprise_alpha: significance level of the "likelihood" test.
        filter_time_constant: low-pass filter on the normalised change before
            the epsilon_m test, in executions (0: none; 1, the default: the
            filtered rate moves halfway to each new change, as the control
            layer filters phi-dot).
        q_initial: Q value of an unvisited (predicate state, action), in units
            of the normalised reward (0.2: optimistic initial values, so a novel
            predicate state is tried before NOOP; docs/interpretation.md).
        quiescence_on: epsilon_m applies to the "normalised" change (the one
            r_aff uses) or to the "raw" change in model units.
        hold: consecutive quiet executions before a model's predicate is 1.
        prior: how the unit-variance prior enters: "replace" or "pseudo".
        magnitude: Sigma(M) of a covariance: "trace", "geometric",
            "frobenius", "std_sum" or "log_trace" (dexter_drake.affordance;
            "log_trace", chosen on the tuning seeds, makes Sigma-dot the
            relative change of the variance).
        q_form: the program's action values: "joint" (one Q table over the
            predicate state, the paper's) or "factored" (one per model's
            predicate, summed; dexter_drake.exploration).
        quiescence_test: how the filtered change is judged quiescent:
            "threshold" (|Sigma-dot| <= epsilon_m, the paper's) or
            "sampling_noise" (|Sigma-dot| + noise_z s_n <= epsilon_m, s_n the
            spread of a stationary model's log-trace change at its sample count
            n; needs magnitude "log_trace", normalisation "none", prior
            "replace"; dexter_drake.change_noise, docs/interpretation.md).
        noise_z: the "sampling_noise" test's multiple of s_n (1.645: one-sided
            95 %).
    """

    epsilon: float = 0.05
    rho: float = 0.05
    epsilon_m: float = 0.1
    learning_rate: float = 0.5
    discount: float = 0.0
    reward: str = "r_aff"
    reward_options: dict[str, float] = dataclasses.field(default_factory=dict)
    normalisation: str = "none"
    surprise: str = "likelihood"
    surprise_alpha: float = 1e-4
    filter_time_constant: float = 1.0
    q_initial: float = 0.2
    quiescence_on: str = "normalised"
    hold: int = 1
    prior: str = "replace"
    magnitude: str = "log_trace"
    q_form: str = "joint"
    quiescence_test: str = "threshold"
    noise_z: float = 1.645


@dataclasses.dataclass
class Scenario:
    """One scene and what the robot explores in it.

    Attributes:
        name: a short name, used for output folders.
        time_step: MultibodyPlant discrete time step, s.
        sampled_output_ports: the plant's force-dependent output ports (contact
            results, hence the load cells) hold the last step's values, Drake's
            default, instead of being computed live from the current state and
            inputs (docs/closing_the_loop.md "Live plant outputs").
        layout: the robot's layout parameters.
        cameras: the head cameras.
        objects: the table and balls.
        behaviours: the actions explored, e.g. ["REACHTOUCH(red)"]; NOOP is
            always added last by the explorer and is not listed here.
        exploration: the model exploration program's parameters.
        control: the control basis's rates, gains and thresholds
            (`dexter_drake.control_config`; docs/control_basis.md).
    """

    name: str = "scenario"
    time_step: float = 0.002
    sampled_output_ports: bool = False
    layout: Layout = dataclasses.field(default_factory=Layout)
    cameras: Cameras = dataclasses.field(default_factory=Cameras)
    objects: list[SceneObject] = dataclasses.field(default_factory=list)
    behaviours: list[str] = dataclasses.field(default_factory=list)
    exploration: Exploration = dataclasses.field(default_factory=Exploration)
    control: ControlConfig = dataclasses.field(default_factory=ControlConfig)


def parse_behaviour(text: str) -> tuple[str, str]:
    """"REACHTOUCH(red)" -> ("REACHTOUCH", "red"); ValueError if malformed."""
    m = _BEHAVIOUR.match(text)
    if not m or m.group(1) not in SCHEMAS:
        raise ValueError(f"{text!r} is not SCHEMA(colour) with SCHEMA one of {', '.join(SCHEMAS)}")
    if m.group(2) not in COLOURS:
        raise ValueError(f"unknown colour {m.group(2)!r} in {text!r}; known: {', '.join(sorted(COLOURS))}")
    return m.group(1), m.group(2)


def validate(scenario: Scenario, file: str = "<scenario>") -> Scenario:
    """Checks the meaning of a loaded scenario; raises ConfigError naming the field."""

    def fail(field: str, reason: str):
        raise ConfigError(file, field, reason)

    def within(field: str, value: float, low: float, high: float, *, open_low: bool = False):
        if not math.isfinite(value):
            fail(field, f"must be finite, got {value}")
        if not (low < value if open_low else low <= value):
            fail(field, f"must be {'>' if open_low else '>='} {low:g}, got {value:g}")
        if value > high:
            fail(field, f"must be <= {high:g}, got {value:g}")

    def point(field: str, values: list, n: int = 3, bound: float = MAX_DISTANCE_M):
        if len(values) != n:
            fail(field, f"must have {n} entries [x, y, z] (m)")
        for v in values:
            within(field, v, -bound, bound)

    check_name(scenario.name, file)
    within("time_step", scenario.time_step, 0.0, 1.0, open_low=True)
    lay = scenario.layout
    point("layout.torso_position", lay.torso_position)
    for key in ("shoulder_spacing", "shoulder_height", "camera_baseline"):
        within(f"layout.{key}", getattr(lay, key), 0.0, MAX_SIZE_M, open_low=True)
    for key in ("pan_above_shoulders", "tilt_above_pan"):
        within(f"layout.{key}", getattr(lay, key), -MAX_SIZE_M, MAX_SIZE_M)
    cam = scenario.cameras
    within("cameras.width", cam.width, 1, MAX_IMAGE_PX)
    within("cameras.height", cam.height, 1, MAX_IMAGE_PX)
    within("cameras.settle_frames", cam.settle_frames, 1, 100)
    within("cameras.settle_gap_frames", cam.settle_gap_frames, 0, 100)
    if not 0.0 < cam.fov_y < math.pi:
        fail("cameras.fov_y", f"must be in (0, pi) rad, got {cam.fov_y}")
    within("cameras.rate", cam.rate, 0.0, MAX_RATE_HZ, open_low=True)
    within("cameras.far", cam.far, 0.0, 10 * MAX_DISTANCE_M, open_low=True)
    if not 0.0 < cam.near < cam.far:
        fail("cameras.near", "need 0 < near < far")

    names = set()
    for i, obj in enumerate(scenario.objects):
        at = f"objects[{i}]"
        check_name(obj.name, file, f"{at}.name")
        if obj.name in names:
            fail(f"{at}.name", f"duplicate object name {obj.name!r}")
        names.add(obj.name)
        if obj.colour not in COLOURS:
            fail(f"{at}.colour", f"unknown colour {obj.colour[:40]!r}; known: {', '.join(sorted(COLOURS))}")
        if obj.shape not in SHAPES:
            fail(f"{at}.shape", f"unknown shape {obj.shape[:40]!r}; known: {', '.join(SHAPES)}")
        point(f"{at}.position", obj.position)
        want = 1 if obj.shape == "ball" else 3
        if obj.size and len(obj.size) != want:
            fail(f"{at}.size", f"a {obj.shape} needs {want} size entries")
        for v in obj.size:
            within(f"{at}.size", v, 0.0, MAX_SIZE_M, open_low=True)
        within(f"{at}.mass", obj.mass, 0.0, MAX_MASS_KG, open_low=True)
        if obj.relocation_units not in ("m2", "m"):
            fail(f"{at}.relocation_units", f"must be 'm2' (variance) or 'm' (spread), got {obj.relocation_units[:40]!r}")
        spread_bound = math.sqrt(MAX_RELOCATION_M2) if obj.relocation_units == "m" else MAX_RELOCATION_M2
        within(f"{at}.relocation_variance", obj.relocation_variance, 0.0, spread_bound)
        within(f"{at}.appears_after", obj.appears_after, 0, MAX_COUNT)
        if obj.relocation_law not in RELOCATION_LAWS:
            fail(f"{at}.relocation_law", f"must be one of {', '.join(RELOCATION_LAWS)}, got {obj.relocation_law[:40]!r}")
        if obj.relocation_law == "uniform" and (
                len(obj.relocation_extent) != 2
                or not all(math.isfinite(e) and 0.0 < e <= MAX_SIZE_M for e in obj.relocation_extent)):
            fail(f"{at}.relocation_extent", "the uniform law needs 2 half-widths [x, y] > 0 (m)")
        if obj.relocation_law != "uniform" and obj.relocation_extent:
            fail(f"{at}.relocation_extent", "only the 'uniform' relocation_law takes an extent")
        if obj.drift and (len(obj.drift) != 3 or not all(math.isfinite(v) and abs(v) <= MAX_SIZE_M
                                                          for v in obj.drift)):
            fail(f"{at}.drift", "must have 3 finite entries [x, y, z] (m per action)")
        if obj.drift and obj.shape != "ball":
            fail(f"{at}.drift", "only a ball can drift")
        for j, d in enumerate(obj.displacements):
            within(f"{at}.displacements[{j}].after", d.after, 0, MAX_COUNT)
            point(f"{at}.displacements[{j}].offset", d.offset)

    colours_present = {o.colour for o in scenario.objects}
    seen = set()
    for i, text in enumerate(scenario.behaviours):
        if len(text) > 2 * NAME_MAX_LENGTH:
            fail(f"behaviours[{i}]", f"longer than {2 * NAME_MAX_LENGTH} characters")
        try:
            _, col = parse_behaviour(text)
        except ValueError as e:
            fail(f"behaviours[{i}]", str(e))
        if text.replace(" ", "") in seen:
            fail(f"behaviours[{i}]", f"duplicate behaviour {text!r}")
        seen.add(text.replace(" ", ""))
        if col not in colours_present:
            fail(f"behaviours[{i}]", f"no object of colour {col!r} in the scenario")

    ex = scenario.exploration
    within("exploration.epsilon", ex.epsilon, 0.0, 1.0)
    within("exploration.rho", ex.rho, 0.0, 10.0)
    within("exploration.epsilon_m", ex.epsilon_m, 0.0, 1e6)
    within("exploration.learning_rate", ex.learning_rate, 0.0, 1.0, open_low=True)
    if not (math.isfinite(ex.discount) and 0.0 <= ex.discount < 1.0):
        fail("exploration.discount", f"must be in [0, 1), got {ex.discount}")
    within("exploration.hold", ex.hold, 1, MAX_COUNT)
    within("exploration.filter_time_constant", ex.filter_time_constant, 0.0, MAX_TIME_CONSTANT)
    within("exploration.q_initial", ex.q_initial, 0.0, 1.0)
    within("exploration.noise_z", ex.noise_z, 0.0, MAX_NOISE_Z)
    if not (math.isfinite(ex.surprise_alpha) and 0.0 < ex.surprise_alpha < 1.0):
        fail("exploration.surprise_alpha", f"must be in (0, 1), got {ex.surprise_alpha}")
    validate_control(scenario.control, file)
    return scenario


def load_scenario(filename: str | Path) -> Scenario:
    """Loads and validates a scenario YAML file."""
    return validate(load_typed(Scenario, filename=filename), str(filename))


def loads_scenario(data: str, name: str = "<string>") -> Scenario:
    """Loads and validates a scenario from YAML text."""
    return validate(load_typed(Scenario, data=data, name=name), name)


SHIPPED = {
    "station": "station.yaml",
    "table": "table.yaml",
    "three-objects": "three_objects.yaml",
    "novel-surprise": "novel_surprise.yaml",
    "noisy-tv": "noisy_tv.yaml",
    "unreachable": "unreachable.yaml",
    "drifting": "drifting.yaml",
    "many-objects": "many_objects.yaml",
}

#: The shipped scenarios that test a curiosity (docs/rewards.md): the trap object of each.
TRAPS = {"noisy-tv": "tv_ball", "unreachable": "far_ball", "drifting": "drifting_ball",
         "many-objects": None}


def shipped_scenario_path(name: str) -> Path:
    """Path of a scenario shipped in `models/scenarios/` ("table", "three-objects", ...)."""
    if name not in SHIPPED:
        raise KeyError(f"no shipped scenario {name!r}; shipped: {', '.join(SHIPPED)}")
    return Path(str(resources.files("dexter_drake.models").joinpath("scenarios", SHIPPED[name])))


def resolve_scenario(name_or_path: str | Path) -> Scenario:
    """Loads a shipped scenario by name, or a scenario file by path.

    Neither (e.g. the file name "three_objects" of the shipped "three-objects"):
    a ConfigError listing the shipped names.
    """
    if str(name_or_path) in SHIPPED:
        return load_scenario(shipped_scenario_path(str(name_or_path)))
    if not Path(name_or_path).exists():
        raise ConfigError(str(name_or_path), "", "no such file and no shipped scenario of that name; "
                          f"shipped: {', '.join(SHIPPED)}")
    return load_scenario(name_or_path)
