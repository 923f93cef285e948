"""The sampled world: the paper's "realistic Dexter simulator" (Sec. IV).

The paper ran one trial on Dexter and 24 more in a simulator that drew, for
each action, MMI success from the likelihood learned on the robot and features
from a generative model of the scene. This module is that generative model,
as plain functions of (scenario, calibration, seed, trial, step):

* the scene at step k (k actions already taken): each object present once
  k >= appears_after, at its nominal position plus the displacements whose
  `after` <= k, relocated in x and y by a Gaussian of variance
  `relocation_variance_m2(obj)` (m^2 per axis; the scenario may give it as a
  spread in m) drawn afresh for every step, and drawn again while a ball would
  lie off the table (`relocated_position`, the law the robot's director shares);
* the features an action measures immediately before it runs (Sec. III:
  means, velocities, volumes of sigma), with perception noise:
  SEARCHTRACK f_s = [u (2) px, u-dot (2) px/s, gamma_u px^2] and
  REACHTOUCH f_r = [x (3) m, x-dot (3) m/s, gamma_x m^3];
* MMI success drawn from the calibrated likelihood: SEARCHTRACK succeeds with
  `success_visible` when its colour is present; REACHTOUCH with
  `success_in_reach` when the object is within `reach_radius` of a shoulder,
  `success_out_of_reach` otherwise; nothing succeeds on an absent colour.

Every draw of step k comes from a stream keyed by what it is for: an object's
relocation from rng_stream(seed, trial, k, RNG_RELOCATE, object index) (the
law the physics director shares), and the perception noise and success
uniforms of all behaviours from rng_stream(seed, trial, k, RNG_NOISE) and
(..., RNG_SUCCESS) in a fixed layout (`step_draws`). So an outcome does not
depend on what was drawn before it, and a trial is the same in any process.

The likelihoods and noise levels come from a calibration file
(`models/calibration/paper.yaml`), loaded with Drake's typed YAML loader, and
`fit_calibration` refits one from robot outcomes.
"""

# No `from __future__ import annotations`: Drake's typed YAML loader reads
# dataclass field types at run time.
import dataclasses
import functools
import math
from importlib import resources
from pathlib import Path
from typing import Sequence

import numpy as np

from dexter_drake.errors import ConfigError
from dexter_drake.qlearning import ReusedStream, first_normals, first_uniforms, rng_draws
from dexter_drake.scenario import MAX_DISTANCE_M, MAX_IMAGE_PX, MAX_SIZE_M, Scenario, SceneObject, parse_behaviour
from dexter_drake.typed_yaml import load_typed

FEATURE_DIMS = {"SEARCHTRACK": 5, "REACHTOUCH": 7}

# Purposes of the random streams (the fourth key of rng_stream).
RNG_RELOCATE, RNG_SUCCESS, RNG_NOISE = 11, 12, 13
#: Purpose key of a relocation's redraws (rng_stream(seed, trial, step, RNG_REDRAW, index, attempt)).
RNG_REDRAW = 21
_MAX_DIM = 7
_CONTEXT_BLOCK = 8  # steps whose contexts `SampledWorld.context` computes together


@functools.lru_cache(maxsize=64)
def _relocation(seed: int, trial: int, step: int, index: int, variance: float) -> np.ndarray:
    out = rng_draws(seed, trial, step, RNG_RELOCATE, index).normal(0.0, math.sqrt(variance), 2)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=64)
def _uniform_relocation(seed: int, trial: int, step: int, index: int,
                        extent: tuple[float, float]) -> np.ndarray:
    out = rng_draws(seed, trial, step, RNG_RELOCATE, index).uniform(-1.0, 1.0, 2) * np.asarray(extent)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=16)
def step_draws(seed: int, trial: int, step: int, n_behaviours: int) -> tuple[np.ndarray, np.ndarray]:
    """The perception-noise and success draws of one step, in a fixed layout.

    Returns:
        noise (n_behaviours, 7) standard normals and success (n_behaviours,)
        uniforms, read-only (cached: a step is asked for its context, then run).
    """
    noise = rng_draws(seed, trial, step, RNG_NOISE).standard_normal((n_behaviours, _MAX_DIM))
    success = rng_draws(seed, trial, step, RNG_SUCCESS).random(n_behaviours)
    noise.flags.writeable = False
    success.flags.writeable = False
    return noise, success


@dataclasses.dataclass
class CameraCalibration:
    """A pinhole model of the left camera at the head's resting pose.

    Attributes:
        position: camera centre in the world, m.
        target: the point the optical axis looks at, m.
        focal_length: pixels.
        image_size: [width, height], pixels.
    """

    position: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.11, 1.50])
    target: list[float] = dataclasses.field(default_factory=lambda: [0.62, 0.0, 0.75])
    focal_length: float = 250.0
    image_size: list[float] = dataclasses.field(default_factory=lambda: [320.0, 240.0])


@dataclasses.dataclass
class BehaviourCalibration:
    """Success likelihood and feature model of one schema.

    Attributes:
        success_in_range: Pr(MMI | stimulus present and in range).
        success_out_of_range: Pr(MMI | stimulus present, out of range).
        noise: perception noise std per feature (feature units; the volume or
            area entry is relative, a fraction of the true value).
        model_scale: per feature, the unit in which the affordance model holds
            it (its perception resolution), so that the prior's unit variance
            means one resolution unit in every dimension.
    """

    success_in_range: float = 0.9
    success_out_of_range: float = 0.1
    noise: list[float] = dataclasses.field(default_factory=list)
    model_scale: list[float] = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class Calibration:
    """What the sampled world needs to imitate the robot.

    Attributes:
        name: a label, e.g. "paper".
        reach_origins: shoulder centres, m.
        reach_radius: how far from a shoulder a hand can touch, m.
        camera: the left camera's pinhole model.
        searchtrack: SEARCHTRACK's calibration (5 features).
        reachtouch: REACHTOUCH's calibration (7 features).
    """

    name: str = "paper"
    reach_origins: list[list[float]] = dataclasses.field(
        default_factory=lambda: [[0.0, 0.4, 1.1], [0.0, -0.4, 1.1]])
    reach_radius: float = 0.95
    camera: CameraCalibration = dataclasses.field(default_factory=CameraCalibration)
    searchtrack: BehaviourCalibration = dataclasses.field(default_factory=lambda: BehaviourCalibration(
        0.95, 0.0, [2.0, 2.0, 5.0, 5.0, 0.05], [2.0, 2.0, 5.0, 5.0, 100.0]))
    reachtouch: BehaviourCalibration = dataclasses.field(default_factory=lambda: BehaviourCalibration(
        0.9, 0.1, [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.05], [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 1e-5]))

    def behaviour(self, schema: str) -> BehaviourCalibration:
        return self.searchtrack if schema == "SEARCHTRACK" else self.reachtouch


#: Bounds of a calibration's numbers (feature units: px, px/s, m, m/s; the last entry
#: relative), wide enough for any real camera and arm and narrow enough that no scaled
#: feature, square or scatter sum can overflow a float.
MAX_NOISE = 1e3
MODEL_SCALE_RANGE = (1e-9, 1e6)
MAX_FOCAL_LENGTH_PX = 1e5


def validate_calibration(cal: Calibration, file: str = "<calibration>") -> Calibration:
    """Checks meaning and physical ranges; ConfigError naming the field."""
    def finite_in(field: str, values, low: float, high: float, what: str):
        for x in values:
            if not (math.isfinite(x) and low <= x <= high):
                raise ConfigError(file, field, f"{what}, got {x:g}")

    if not cal.reach_origins or any(len(o) != 3 for o in cal.reach_origins):
        raise ConfigError(file, "reach_origins", "need at least one [x, y, z] (m)")
    for i, o in enumerate(cal.reach_origins):
        finite_in(f"reach_origins[{i}]", o, -MAX_DISTANCE_M, MAX_DISTANCE_M,
                  f"must be within {MAX_DISTANCE_M:g} m")
    if not (math.isfinite(cal.reach_radius) and 0.0 < cal.reach_radius <= MAX_SIZE_M):
        raise ConfigError(file, "reach_radius", f"must be in (0, {MAX_SIZE_M:g}] m, got {cal.reach_radius}")
    cam = cal.camera
    if len(cam.position) != 3 or len(cam.target) != 3:
        raise ConfigError(file, "camera.position", "position and target need 3 entries (m)")
    finite_in("camera.position", cam.position, -MAX_DISTANCE_M, MAX_DISTANCE_M, f"must be within {MAX_DISTANCE_M:g} m")
    finite_in("camera.target", cam.target, -MAX_DISTANCE_M, MAX_DISTANCE_M, f"must be within {MAX_DISTANCE_M:g} m")
    axis = np.asarray(cam.target, float) - np.asarray(cam.position, float)
    if np.linalg.norm(axis) < 1e-3:
        raise ConfigError(file, "camera.target", "must be at least 1 mm from camera.position (it sets the optical axis)")
    if np.linalg.norm(np.cross(axis / np.linalg.norm(axis), [0.0, 0.0, 1.0])) < 1e-6:
        raise ConfigError(file, "camera.target", "the optical axis must not be vertical (the image's "
                                                 "horizontal is the axis crossed with z)")
    if not (math.isfinite(cam.focal_length) and 0.0 < cam.focal_length <= MAX_FOCAL_LENGTH_PX):
        raise ConfigError(file, "camera.focal_length", f"must be in (0, {MAX_FOCAL_LENGTH_PX:g}] px, "
                                                       f"got {cam.focal_length}")
    if len(cam.image_size) != 2 or any(not (math.isfinite(s) and 0 < s <= MAX_IMAGE_PX) for s in cam.image_size):
        raise ConfigError(file, "camera.image_size", f"need [width, height] in (0, {MAX_IMAGE_PX}] px")
    for schema in FEATURE_DIMS:
        key = schema.lower()
        b = cal.behaviour(schema)
        for name in ("success_in_range", "success_out_of_range"):
            p = getattr(b, name)
            if not 0.0 <= p <= 1.0:
                raise ConfigError(file, f"{key}.{name}", f"a probability in [0, 1], got {p}")
        for name in ("noise", "model_scale"):
            v = getattr(b, name)
            if len(v) != FEATURE_DIMS[schema]:
                raise ConfigError(file, f"{key}.{name}", f"need {FEATURE_DIMS[schema]} entries, got {len(v)}")
        finite_in(f"{key}.noise", b.noise, 0.0, MAX_NOISE, f"entries must be in [0, {MAX_NOISE:g}] (feature units)")
        low, high = MODEL_SCALE_RANGE
        finite_in(f"{key}.model_scale", b.model_scale, low, high, f"entries must be in [{low:g}, {high:g}]")
    return cal


def load_calibration(filename: str | Path) -> Calibration:
    """Loads and checks a calibration YAML file."""
    return validate_calibration(load_typed(Calibration, filename=filename), str(filename))


def paper_calibration_path() -> Path:
    """The shipped calibration for the paper's setting."""
    return Path(str(resources.files("dexter_drake.models").joinpath("calibration", "paper.yaml")))


def paper_calibration() -> Calibration:
    return load_calibration(paper_calibration_path())


# -- the scene -----------------------------------------------------------------

def object_volume(obj: SceneObject) -> float:
    """m^3: a ball's 4/3 pi r^3 or the table top's box volume."""
    if obj.shape == "ball":
        r = obj.size[0] if obj.size else 0.04
        return 4.0 / 3.0 * math.pi * r ** 3
    size = obj.size or [0.7, 1.1, 0.04]
    return float(size[0] * size[1] * size[2])


def relocation_variance_m2(obj: SceneObject) -> float:
    """The relocation variance per horizontal axis in m^2, whatever the scenario's units."""
    v = float(obj.relocation_variance)
    return v * v if obj.relocation_units == "m" else v


def object_present(obj: SceneObject, step: int) -> bool:
    return step >= obj.appears_after


def relocates(obj: SceneObject) -> bool:
    """Whether the object is moved afresh before every action."""
    return obj.relocation_law == "uniform" or relocation_variance_m2(obj) > 0.0


def nominal_position(obj: SceneObject, step: int) -> np.ndarray:
    """The object's nominal position at step k: position plus k drifts plus the displacements due by then."""
    p = np.array(obj.position, dtype=float)
    if obj.drift:
        p += step * np.asarray(obj.drift, dtype=float)
    for d in obj.displacements:
        if step >= d.after:
            p += np.asarray(d.offset, dtype=float)
    return p


#: Draws allowed per ball before the law gives up (falls back to the nearest
#: point on the usable top).
MAX_ATTEMPTS = 200

DEFAULT_BALL_RADIUS = 0.04


@dataclasses.dataclass(frozen=True)
class TableTop:
    """The region of the table where a ball's centre may be.

    Attributes:
        centre: [x, y] of the top face's centre, m.
        half_size: [half length x, half width y] of the top face, m.
        height: z of the top face, m.
    """

    centre: tuple[float, float]
    half_size: tuple[float, float]
    height: float

    def usable(self, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) corners in x, y where a ball of `radius` rests wholly on the top."""
        c = np.asarray(self.centre, float)
        h = np.maximum(np.asarray(self.half_size, float) - radius, 0.0)
        return c - h, c + h

    def contains(self, xy: Sequence[float], radius: float) -> bool:
        (x0, y0), (x1, y1) = _bounds(self, radius)
        x, y = float(xy[0]), float(xy[1])
        return x0 <= x <= x1 and y0 <= y <= y1


@functools.lru_cache(maxsize=64)
def _usable_bounds(top: TableTop, radius: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """`top.usable(radius)` as floats, made once per ball (every relocation draw is tested)."""
    lo, hi = top.usable(radius)
    return (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))


def ball_radius(obj: SceneObject) -> float:
    """A ball's radius, m."""
    return float(obj.size[0]) if obj.size else DEFAULT_BALL_RADIUS


def table_top(scenario: Scenario) -> TableTop | None:
    """The first table of the scenario, or None (balls are then not bounded)."""
    for obj in scenario.objects:
        if obj.shape == "table":
            size = obj.size or [0.70, 1.10, 0.04]
            return TableTop((float(obj.position[0]), float(obj.position[1])),
                            (0.5 * float(size[0]), 0.5 * float(size[1])), float(obj.position[2]))
    return None


def relocation_draw(obj: SceneObject, index: int, step: int, seed: int, trial: int, attempt: int) -> np.ndarray:
    """Draw number `attempt` of the object's position before action `step`: nominal plus
    N(0, variance) in x and y (or, with the "uniform" law, U(-1, 1) times the extent), from
    rng_stream(seed, trial, step, RNG_RELOCATE, index) (attempt 0) or
    rng_stream(seed, trial, step, RNG_REDRAW, index, attempt)."""
    p = nominal_position(obj, step)
    if not relocates(obj):
        return p
    uniform = obj.relocation_law == "uniform"
    if attempt == 0:
        if uniform:
            p[:2] += _uniform_relocation(int(seed), int(trial), int(step), int(index),
                                         tuple(float(e) for e in obj.relocation_extent))
        else:
            p[:2] += _relocation(int(seed), int(trial), int(step), int(index), relocation_variance_m2(obj))
        return p
    rng = rng_draws(seed, trial, step, RNG_REDRAW, index, attempt)  # drawn at once below
    if uniform:
        p[:2] += rng.uniform(-1.0, 1.0, 2) * np.asarray(obj.relocation_extent, float)
    else:
        p[:2] += rng.normal(0.0, math.sqrt(relocation_variance_m2(obj)), 2)
    return p


def relocated_position(obj: SceneObject, index: int, step: int, seed: int, trial: int, top: TableTop | None,
                       start: int = 0, max_attempts: int = MAX_ATTEMPTS) -> tuple[np.ndarray, int, bool]:
    """The relocation law of both worlds: the first draw from `start` on whose ball lies on the table.

    The paper places the balls "in random locations on the table" (Sec. IV-A):
    a ball's draw beyond the table's usable top is drawn again, so each axis's
    relocation is a Gaussian truncated to the table. Objects other than balls,
    and scenes without a table, keep the first draw.

    Returns:
        (position, the attempt used, clamped: no draw fitted within
        `max_attempts`, or the object has no variance and is off the table, so
        the last draw was moved to the nearest usable point).
    """
    attempt = start
    if top is None or obj.shape != "ball":
        return relocation_draw(obj, index, step, seed, trial, attempt), attempt, False
    r = ball_radius(obj)
    (x0, y0), (x1, y1) = _bounds(top, r)
    while True:
        p = relocation_draw(obj, index, step, seed, trial, attempt)
        x, y = p[:2].tolist()
        if x0 <= x <= x1 and y0 <= y <= y1:  # = top.contains(p, r)
            return p, attempt, False
        attempt += 1
        if attempt >= max_attempts or not relocates(obj):
            lo, hi = top.usable(r)
            p[:2] = np.clip(p[:2], lo, hi)
            return p, attempt, True


def _bounds(top: TableTop, radius: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """`top.usable(radius)` as floats (cached when the top's fields are hashable)."""
    try:
        return _usable_bounds(top, float(radius))
    except TypeError:  # fields given as lists: not hashable, so not cached
        lo, hi = top.usable(radius)
        return (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))


def _gaussian_ball_law(obj: SceneObject, top: TableTop | None):
    """For a ball on `top` relocated by a Gaussian about a fixed nominal position: (nominal
    (x, y, z), standard deviation, usable lower (x, y), upper (x, y)) as floats, what the short
    way of its first draw needs; None for any other object or law."""
    if (top is None or obj.shape != "ball" or obj.relocation_law != "gaussian" or obj.drift
            or obj.displacements or relocation_variance_m2(obj) <= 0.0):
        return None
    return (tuple(float(v) for v in obj.position), math.sqrt(relocation_variance_m2(obj)),
            *_bounds(top, ball_radius(obj)))


def object_position(obj: SceneObject, index: int, step: int, seed: int, trial: int,
                    top: TableTop | None = None) -> np.ndarray:
    """Where the object is before action `step` under the shared law (`relocated_position`);
    `top`: the scenario's table (None: not bounded)."""
    return relocated_position(obj, index, step, seed, trial, top)[0]


def _camera_frame(cam: CameraCalibration) -> tuple[np.ndarray, np.ndarray]:
    c = np.asarray(cam.position, float)
    z = np.asarray(cam.target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return c, np.stack([x, y, z])  # rows: camera axes in world


def project(cam: CameraCalibration, point: Sequence[float]) -> tuple[np.ndarray, float]:
    """Pixel coordinates (u right, v down) and depth (m) of a world point."""
    c, r = _camera_frame(cam)
    pc = r @ (np.asarray(point, float) - c)
    depth = float(pc[2])
    uv = cam.focal_length * pc[:2] / max(depth, 1e-6) + 0.5 * np.asarray(cam.image_size, float)
    return uv, depth


def visible_area(obj: SceneObject, cam: CameraCalibration, point: np.ndarray, depth: float) -> float:
    """Approximate image area of the object, px^2 (pinhole, object facing the camera)."""
    if obj.shape == "ball":
        r = obj.size[0] if obj.size else 0.04
        area = math.pi * r * r
    else:
        size = obj.size or [0.7, 1.1, 0.04]
        view = np.asarray(cam.position, float) - point
        area = size[0] * size[1] * abs(view[2]) / max(np.linalg.norm(view), 1e-9)
    return cam.focal_length ** 2 * area / max(depth, 1e-6) ** 2


def in_reach(cal: Calibration, point: Sequence[float]) -> bool:
    """Whether `point` lies within `reach_radius` of a shoulder (Euclidean distance, m)."""
    x, y, z = map(float, point)
    return min(math.sqrt((x - ox) ** 2 + (y - oy) ** 2 + (z - oz) ** 2)
               for ox, oy, oz in cal.reach_origins) <= cal.reach_radius


@dataclasses.dataclass(frozen=True, init=False)
class ActionOutcome:
    """The world's answer to one action request (see systems/explorer.py).

    Attributes:
        request_id: the request answered (= the number of actions before it).
        action: the action index (NOOP included).
        success: MMI reward came.
        features: f measured immediately before the action ran (empty for NOOP
            or when its stimulus is absent).
        defined: per behaviour, whether a stimulus for it is present now (for
            the "-" predicate), measured after the action, for the next state.
        context: per behaviour, the features it would measure now (after the
            action, before the next one), NaN where undefined; (n, 7) padded
            with NaN beyond a behaviour's dimension.
    """

    request_id: int
    action: int
    success: bool
    features: tuple[float, ...]
    defined: tuple[bool, ...]
    context: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 7)))

    def __init__(self, request_id: int, action: int, success: bool, features: tuple[float, ...],
                 defined: tuple[bool, ...], context: np.ndarray | None = None):
        # __dict__ filled at once: the frozen dataclass's __init__ (a setattr per field) costs more.
        self.__dict__.update(request_id=request_id, action=action, success=success, features=features,
                             defined=defined, context=np.zeros((0, 7)) if context is None else context)

    # Immutable (its arrays are never written), so a Drake state clone shares it.
    def __copy__(self) -> "ActionOutcome":
        return self

    def __deepcopy__(self, memo) -> "ActionOutcome":
        return self


class SampledWorld:
    """The generative model of a scenario's scene, for a list of behaviours.

    Args:
        scenario: the objects (positions, variances, appearances, moves).
        calibration: likelihoods and noise.
        behaviours: the action names, e.g. ("REACHTOUCH(red)", ...), without NOOP.
    """

    def __init__(self, scenario: Scenario, calibration: Calibration, behaviours: Sequence[str]):
        self.scenario = scenario
        self.calibration = calibration
        self.behaviours = tuple(behaviours)
        self._parsed = [parse_behaviour(b) for b in self.behaviours]
        self._top = table_top(scenario)
        self._objects = []
        for schema, colour in self._parsed:
            idx = next((i for i, o in enumerate(scenario.objects) if o.colour == colour), None)
            if idx is None:
                raise ConfigError(scenario.name, "behaviours", f"no object of colour {colour!r}")
            self._objects.append(idx)
        # Per behaviour, what `features` needs, computed once (same arithmetic as before).
        self._noise = [np.asarray(calibration.behaviour(sc).noise, float) for sc, _ in self._parsed]
        self._volume = [object_volume(scenario.objects[i]) for i in self._objects]
        self._camera = _camera_frame(calibration.camera)
        self._half_image = 0.5 * np.asarray(calibration.camera.image_size, float)
        # (seed, trial, step) -> (context, defined, features finite, success probability), the
        # last few blocks' (`_context_block`).
        self._steps: dict[tuple[int, int, int], tuple] = {}
        self._dims = [FEATURE_DIMS[sc] for sc, _ in self._parsed]
        self._laws = {oi: _gaussian_ball_law(scenario.objects[oi], self._top) for oi in set(self._objects)}
        self._reach = ([tuple(map(float, o)) for o in calibration.reach_origins], calibration.reach_radius)
        self._stream = ReusedStream()  # every draw of a context block, made at once
        # The same per behaviour as rows, for a block's arithmetic over behaviours at once.
        self._noise_rows = np.zeros((len(self._parsed), _MAX_DIM))
        for a, noise in enumerate(self._noise):
            self._noise_rows[a, :noise.shape[0]] = noise
        self._volumes = np.asarray(self._volume, float)
        self._behaviour_index = np.arange(len(self._parsed))
        self._last_feature = np.asarray(self._dims) - 1

    def _draws(self, seed: int, trial: int, step: int):
        return step_draws(int(seed), int(trial), int(step), len(self.behaviours))

    def _position(self, index: int, step: int, seed: int, trial: int) -> np.ndarray:
        return self._positions(index, int(step), int(seed), int(trial))

    @functools.lru_cache(maxsize=64)
    def _positions(self, index: int, step: int, seed: int, trial: int) -> np.ndarray:
        p = object_position(self.scenario.objects[index], index, step, seed, trial, self._top)
        p.flags.writeable = False
        return p

    def feature_dim(self, action: int) -> int:
        return FEATURE_DIMS[self._parsed[action][0]]

    def model_scale(self, action: int) -> tuple[float, ...]:
        return tuple(self.calibration.behaviour(self._parsed[action][0]).model_scale)

    def defined(self, step: int) -> tuple[bool, ...]:
        """Per behaviour: is its colour's object in the scene before action `step`."""
        return tuple(object_present(self.scenario.objects[i], step) for i in self._objects)

    def features(self, action: int, step: int, seed: int, trial: int) -> np.ndarray:
        """The features action `action` measures before it runs at `step` (NaN if absent)."""
        out = np.full(self._dims[action], np.nan)
        self._features_into(out, action, step, seed, trial)
        return out

    def _features_into(self, out: np.ndarray, action: int, step: int, seed: int, trial: int) -> None:
        """Writes `features` into `out` (its first dim entries); leaves it alone if absent."""
        schema, _ = self._parsed[action]
        oi = self._objects[action]
        obj = self.scenario.objects[oi]
        dim = self._dims[action]
        if not object_present(obj, step):
            return
        p = self._position(oi, step, seed, trial)
        e = self._draws(seed, trial, step)[0][action, :dim] * self._noise[action]
        if schema == "REACHTOUCH":
            out[:3] = p + e[:3]
            out[3:6] = e[3:6]
            out[6] = self._volume[action] * (1.0 + e[6])
            return
        cam = self.calibration.camera
        c, r = self._camera
        pc = r @ (p - c)
        depth = float(pc[2])
        uv = cam.focal_length * pc[:2] / max(depth, 1e-6) + self._half_image  # = project(cam, p)
        area = visible_area(obj, cam, p, depth)
        out[:2] = uv + e[:2]
        out[2:4] = e[2:4]
        out[4] = area * (1.0 + e[4])

    def success_probability(self, action: int, step: int, seed: int, trial: int) -> float:
        schema, _ = self._parsed[action]
        oi = self._objects[action]
        obj = self.scenario.objects[oi]
        if not object_present(obj, step):
            return 0.0
        b = self.calibration.behaviour(schema)
        if schema == "SEARCHTRACK":
            return b.success_in_range
        if obj.shape == "table":
            near = nominal_position(obj, step).copy()
            near[0] -= 0.5 * (obj.size[0] if obj.size else 0.7)  # the table's near edge
            reach = in_reach(self.calibration, near)
        else:
            reach = in_reach(self.calibration, self._position(oi, step, seed, trial))
        return b.success_in_range if reach else b.success_out_of_range

    def context(self, step: int, seed: int, trial: int) -> np.ndarray:
        """(n, 7): the features each behaviour would measure before action `step` (NaN-padded).

        Read-only and cached for the last few steps: an outcome asks for the
        context after its action, and the next outcome runs in that context.
        """
        return self._step(int(step), int(seed), int(trial))[0]

    def _step(self, step: int, seed: int, trial: int) -> tuple:
        """What a step's outcome reads, made with its block: (context, defined, per behaviour
        its features finite, per behaviour its object's position (x, y, z) or None where
        absent, the step's success uniforms: `step_draws`' second array)."""
        out = self._steps.get((seed, trial, step))
        if out is None:
            self._context_block(seed, trial, step - step % _CONTEXT_BLOCK)
            out = self._steps[(seed, trial, step)]
        return out

    def _context_block(self, seed: int, trial: int, first: int) -> None:
        """Computes the contexts of steps first .. first + _CONTEXT_BLOCK - 1 at once.

        Every draw still comes from its own step's stream, and every feature is the same
        elementwise arithmetic as `features` (so the same bits), but the REACHTOUCH
        features of a block are computed as arrays over its steps and behaviours: a block
        costs a few array operations instead of a few per step and behaviour. SEARCHTRACK's
        (a projection per step) are computed step by step as in `features`.
        """
        steps = range(first, first + _CONTEXT_BLOCK)
        nb = len(self.behaviours)
        block = np.full((_CONTEXT_BLOCK, nb, 7), np.nan)
        if len(self._steps) >= 8 * _CONTEXT_BLOCK:
            self._steps.clear()
        present, positions = {}, {}
        for oi in sorted(set(self._objects)):
            obj = self.scenario.objects[oi]
            present[oi] = [object_present(obj, k) for k in steps]
            positions[oi] = self._block_positions(oi, first, present[oi], seed, trial)
        reaching = [a for a, (schema, _) in enumerate(self._parsed)
                    if schema == "REACHTOUCH" and any(present[self._objects[a]])]
        if reaching:  # the noise, `step_draws`' first array, from the block's cached table
            noise = first_normals(seed, trial, first, _CONTEXT_BLOCK, nb * _MAX_DIM, RNG_NOISE).reshape(
                _CONTEXT_BLOCK, nb, _MAX_DIM)
            # = `_features_into`'s REACHTOUCH arithmetic, for every reaching behaviour at once
            at = slice(None) if len(reaching) == nb else reaching  # (a slice: cheaper than a list)
            e = noise[:, at, :] * self._noise_rows[at]
            block[:, at, :3] = np.stack([positions[self._objects[a]] for a in reaching], axis=1) + e[:, :, :3]
            block[:, at, 3:6] = e[:, :, 3:6]
            block[:, at, 6] = self._volumes[at] * (1.0 + e[:, :, 6])
            for a in reaching:
                for j in range(_CONTEXT_BLOCK):
                    if not present[self._objects[a]][j]:
                        block[j, a] = np.nan
        uniforms = first_uniforms(seed, trial, first, _CONTEXT_BLOCK, nb, RNG_SUCCESS)  # = step_draws' second array
        for a, (schema, _) in enumerate(self._parsed):
            if schema != "REACHTOUCH" and any(present[self._objects[a]]):
                for j, k in enumerate(steps):
                    self._features_into(block[j, a], a, k, seed, trial)
        block.flags.writeable = False
        # Per step and behaviour: its first `dim` features all finite (those after are NaN).
        finite = np.logical_and.accumulate(np.isfinite(block), axis=2)[:, self._behaviour_index,
                                                                        self._last_feature].tolist()
        defined = list(zip(*(present[oi] for oi in self._objects)))
        rows = {oi: [tuple(p) if here else None for p, here in zip(positions[oi].tolist(), present[oi])]
                for oi in positions}
        where = list(zip(*(rows[oi] for oi in self._objects)))
        for j, k in enumerate(steps):
            self._steps[(seed, trial, k)] = (block[j], defined[j], tuple(finite[j]), where[j], uniforms[j])

    def _block_positions(self, oi: int, first: int, present: list[bool], seed: int, trial: int) -> np.ndarray:
        """(_CONTEXT_BLOCK, 3): object `oi`'s positions before steps first, first + 1, ... (zeros
        where absent), by `object_position`'s law. A ball relocated by a Gaussian about a fixed
        nominal position takes the short way for its first draw, from the block's cached table
        of standard normals (the same numbers: `Generator.normal(0, sd)` is 0 + sd z for them)."""
        law = self._laws[oi]
        if law is None:
            pos = np.zeros((_CONTEXT_BLOCK, 3))
            for j in range(_CONTEXT_BLOCK):
                if present[j]:
                    pos[j] = self._position(oi, first + j, seed, trial)
            return pos
        (nx, ny, nz), sd, (x0, y0), (x1, y1) = law
        stream = self._stream
        rows = []
        for j, (z0, z1) in enumerate(first_normals(seed, trial, first, _CONTEXT_BLOCK, 2, RNG_RELOCATE, oi).tolist()):
            if not present[j]:
                rows.append((0.0, 0.0, 0.0))
                continue
            x, y = nx + (0.0 + sd * z0), ny + (0.0 + sd * z1)  # = relocation_draw's p[:2] += draw
            k = first + j
            attempt = 1
            while not (x0 <= x <= x1 and y0 <= y <= y1):  # off the usable top: drawn again
                if attempt == MAX_ATTEMPTS - 1:  # the law's last draw, then its clamp
                    rows.append(tuple(relocated_position(self.scenario.objects[oi], oi, k, seed, trial, self._top,
                                                         attempt)[0].tolist()))
                    break
                d0, d1 = stream.at(seed, trial, k, RNG_REDRAW, oi, attempt).normal(0.0, sd, 2).tolist()
                x, y = nx + d0, ny + d1
                attempt += 1
            else:
                rows.append((x, y, nz))
        return np.array(rows)

    def _success_p(self, action: int, step: int, position: tuple[float, float, float] | None) -> float:
        """`success_probability` of `action` before `step`, its object at `position` (None:
        absent); the reach test is `in_reach`'s arithmetic inline."""
        if position is None:
            return 0.0
        schema, _ = self._parsed[action]
        b = self.calibration.behaviour(schema)
        if schema == "SEARCHTRACK":
            return b.success_in_range
        if self.scenario.objects[self._objects[action]].shape == "table":  # the table's near edge: no draw
            return self.success_probability(action, step, 0, 0)
        x, y, z = position
        origins, radius = self._reach
        near = min([math.sqrt((x - ox) ** 2 + (y - oy) ** 2 + (z - oz) ** 2) for ox, oy, oz in origins]) <= radius
        return b.success_in_range if near else b.success_out_of_range

    def outcome(self, request_id: int, action: int, seed: int, trial: int) -> ActionOutcome:
        """Runs action `action` as the `request_id`-th action of trial `trial`."""
        step, seed, trial = int(request_id), int(seed), int(trial)
        now, _, finite, where, uniforms = self._step(step, seed, trial)
        context, defined = self._step(step + 1, seed, trial)[:2]  # = context(step + 1), defined(step + 1)
        if action == len(self.behaviours) or not finite[action]:  # NOOP, or no stimulus: nothing measured
            return ActionOutcome(step, action, False, (), defined, context)
        success = uniforms[action] < self._success_p(action, step, where[action])
        return ActionOutcome(step, action, success, tuple(now[action, :self._dims[action]].tolist()),
                             defined, context)


# -- refitting from robot runs --------------------------------------------------

@dataclasses.dataclass(frozen=True)
class OutcomeRecord:
    """One executed behaviour from a robot run, for `fit_calibration`.

    Attributes:
        behaviour: e.g. "REACHTOUCH(red)".
        success: MMI reward came.
        features: the features measured before it ran.
        in_range: whether the stimulus was in range (REACHTOUCH: within reach);
            None: decide from the features with the base calibration's geometry.
    """

    behaviour: str
    success: bool
    features: tuple[float, ...]
    in_range: bool | None = None


def fit_calibration(records: Sequence[OutcomeRecord | tuple], base: Calibration | None = None,
                    min_count: int = 5) -> Calibration:
    """Refits a calibration's likelihoods and noise from robot outcomes.

    Fits, per schema: the success rates in and out of range (a class with fewer
    than `min_count` records keeps the base value), and the noise of the
    velocity features (objects rest between actions, so their spread is noise)
    and of the relative volume/area. Positions and the geometry stay those of
    `base` (a robot run cannot separate scene variance from perception noise).

    Args:
        records: OutcomeRecords or (behaviour, success, features[, in_range]) tuples.
        base: the calibration to start from (default: the shipped paper one).
        min_count: records needed to refit a rate.
    """
    base = base or paper_calibration()
    cal = dataclasses.replace(base, name=f"{base.name}-refit",
                              searchtrack=dataclasses.replace(base.searchtrack,
                                                              noise=list(base.searchtrack.noise)),
                              reachtouch=dataclasses.replace(base.reachtouch,
                                                             noise=list(base.reachtouch.noise)))
    by_schema: dict[str, list[OutcomeRecord]] = {s: [] for s in FEATURE_DIMS}
    for r in records:
        rec = r if isinstance(r, OutcomeRecord) else OutcomeRecord(*r)
        schema, _ = parse_behaviour(rec.behaviour)
        if len(rec.features) != FEATURE_DIMS[schema]:
            raise ValueError(f"{rec.behaviour}: {len(rec.features)} features, expected {FEATURE_DIMS[schema]}")
        by_schema[schema].append(rec)
    for schema, recs in by_schema.items():
        b = cal.behaviour(schema)
        if not recs:
            continue
        if schema == "REACHTOUCH":
            flags = [r.in_range if r.in_range is not None else in_reach(base, r.features[:3]) for r in recs]
        else:
            flags = [True if r.in_range is None else r.in_range for r in recs]
        inside = [r.success for r, f in zip(recs, flags) if f]
        outside = [r.success for r, f in zip(recs, flags) if not f]
        if len(inside) >= min_count:
            b.success_in_range = float(np.mean(inside))
        if len(outside) >= min_count:
            b.success_out_of_range = float(np.mean(outside))
        f = np.array([r.features for r in recs], float)
        if len(recs) >= min_count:
            vel = slice(3, 6) if schema == "REACHTOUCH" else slice(2, 4)
            b.noise[vel] = [float(x) for x in np.sqrt(np.mean(f[:, vel] ** 2, axis=0))]
            size = f[:, -1]
            if np.mean(size) > 0:
                b.noise[-1] = float(np.std(size, ddof=1) / np.mean(size))
    return validate_calibration(cal, "<fit>")
