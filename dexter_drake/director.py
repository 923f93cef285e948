"""The scenario director's law: where each object is before each action.

Between two actions of a model exploration program the director resets the
scene (paper, Sec. IV-A): every ball is relocated about its nominal position
with the scenario's `relocation_variance`, an object is placed once
`appears_after` actions have been taken (before that it is parked out of
view), `displacements` move the nominal position, and the robot goes back to
rest. This module is that law as plain functions of (scenario, step, seed,
trial); `dexter_drake.systems.scenario_director` applies it to a live Drake
Context.

One relocation law for both worlds: the first draw of every relocation is
`dexter_drake.sampled_world.object_position` (the sampled world's law, the
same random stream). Physics adds what the sampled world can ignore:

* a ball rests *on* the table: its centre is at the top face's height plus its
  radius (touching, not interpenetrating) and at zero velocity (a sphere
  released at rest on a level table stays there);
* a draw that would put the ball's centre beyond the table's usable top (the
  top shrunk by the radius) or into a ball already placed is drawn again from
  a fresh stream `rng_stream(seed, trial, step, RNG_REDRAW, index, attempt)`.
  Placement on a rectangle is a product of per-axis truncations, so the
  realised relocation is a Gaussian truncated to the table, per axis; its
  variance is `truncated_normal_variance` (docs/closing_the_loop.md). The
  paper's red and yellow balls (spreads 1 and 5 cm) keep the scenario's
  variance; the blue ball's (25 cm, the table's near edge 19 cm from its
  nominal place) is bounded by the table, as it bounded the experimenter, who
  could not put a ball beside the table either. Overlap
  rejections couple the balls slightly; they are rare (balls 8 cm wide on a
  0.7 x 1.1 m table).

Units: metres, world frame (x forward, z up).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from dexter_drake.qlearning import rng_stream
from dexter_drake.sampled_world import (nominal_position, object_position, object_present,
                                        relocates, relocation_variance_m2)
from dexter_drake.scenario import Scenario, SceneObject

#: Purpose key of the director's redraws (rng_stream(seed, trial, step, RNG_REDRAW, index, attempt)).
RNG_REDRAW = 21

#: Draws allowed per ball before the director gives up (falls back to the
#: nearest point on the usable top, and says so in `Placement.clamped`).
MAX_ATTEMPTS = 200

#: Clearance between a resting ball and the table top, m: zero, the sphere
#: touches the top; point contact then carries its weight with a penetration
#: of a few micrometres.
REST_CLEARANCE = 0.0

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
        lo, hi = self.usable(radius)
        p = np.asarray(xy, float)[:2]
        return bool(np.all(p >= lo) and np.all(p <= hi))


@dataclasses.dataclass(frozen=True)
class Placement:
    """Where one ball goes before an action.

    Attributes:
        name: the object's name.
        present: whether it is in the scene (else it is parked out of view).
        position: its centre, m (world); for a parked ball the nominal
            position (the caller parks it).
        attempts: draws used (1: the shared relocation law's first draw).
        clamped: no draw fitted in MAX_ATTEMPTS; the last draw was moved to
            the nearest usable point.
    """

    name: str
    present: bool
    position: tuple[float, float, float]
    attempts: int = 1
    clamped: bool = False


def ball_radius(obj: SceneObject) -> float:
    """A ball's radius, m."""
    return float(obj.size[0]) if obj.size else DEFAULT_BALL_RADIUS


def table_top(scenario: Scenario) -> TableTop | None:
    """The first table of the scenario, or None (balls then keep the law's z)."""
    for obj in scenario.objects:
        if obj.shape == "table":
            size = obj.size or [0.70, 1.10, 0.04]
            return TableTop((float(obj.position[0]), float(obj.position[1])),
                            (0.5 * float(size[0]), 0.5 * float(size[1])), float(obj.position[2]))
    return None


def _draw(scenario: Scenario, index: int, step: int, seed: int, trial: int, attempt: int) -> np.ndarray:
    """Draw number `attempt` of the relocation: 0 is the sampled world's own draw."""
    obj = scenario.objects[index]
    if attempt == 0 or not relocates(obj):
        return object_position(obj, index, step, seed, trial)
    p = nominal_position(obj, step)
    rng = rng_stream(seed, trial, step, RNG_REDRAW, index, attempt)
    if obj.relocation_law == "uniform":
        p[:2] += rng.uniform(-1.0, 1.0, 2) * np.asarray(obj.relocation_extent, float)
    else:
        p[:2] += rng.normal(0.0, math.sqrt(relocation_variance_m2(obj)), 2)
    return p


def scene_at(scenario: Scenario, step: int, seed: int, trial: int,
             max_attempts: int = MAX_ATTEMPTS) -> list[Placement]:
    """The balls' placements before action `step` (`step` actions already taken).

    Args:
        scenario: the objects (positions, variances, appearances, moves).
        step: the number of actions taken so far.
        seed, trial: keys of the random streams.
        max_attempts: draws per ball before clamping.

    Returns:
        One Placement per ball, in scenario order (tables are welded, absent).
    """
    top = table_top(scenario)
    placed: list[tuple[np.ndarray, float]] = []
    out = []
    for index, obj in enumerate(scenario.objects):
        if obj.shape != "ball":
            continue
        r = ball_radius(obj)
        if not object_present(obj, step):
            p = nominal_position(obj, step)
            out.append(Placement(obj.name, False, tuple(float(x) for x in p), 0))
            continue
        attempt, clamped = 0, False
        while True:
            p = _draw(scenario, index, step, seed, trial, attempt)
            on_table = top is None or top.contains(p, r)
            free = all(np.linalg.norm(p[:2] - q[:2]) >= r + rq for q, rq in placed)
            if on_table and free:
                break
            attempt += 1
            if attempt >= max_attempts or not relocates(obj):
                lo, hi = top.usable(r) if top is not None else (p[:2], p[:2])
                p[:2] = np.clip(p[:2], lo, hi)
                clamped = True
                break
        if top is not None:
            p[2] = top.height + r + REST_CLEARANCE
        placed.append((p, r))
        out.append(Placement(obj.name, True, tuple(float(x) for x in p), attempt + 1, clamped))
    return out


def truncated_normal_variance(sigma: float, lower: float, upper: float) -> float:
    """Variance of N(0, sigma^2) truncated to [lower, upper] (the realised relocation).

    Var = sigma^2 [1 + (a phi(a) - b phi(b)) / Z - ((phi(a) - phi(b)) / Z)^2],
    a = lower / sigma, b = upper / sigma, Z = Phi(b) - Phi(a).
    """
    if sigma <= 0.0:
        return 0.0
    a, b = lower / sigma, upper / sigma

    def pdf(x: float) -> float:
        return 0.0 if math.isinf(x) else math.exp(-0.5 * x * x) / math.sqrt(2.0 * math.pi)

    def cdf(x: float) -> float:
        return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))

    z = cdf(b) - cdf(a)
    ta = 0.0 if math.isinf(a) else a * pdf(a)
    tb = 0.0 if math.isinf(b) else b * pdf(b)
    m = (pdf(a) - pdf(b)) / z
    return sigma * sigma * (1.0 + (ta - tb) / z - m * m)


def expected_relocation_variance(scenario: Scenario, name: str, step: int = 0) -> tuple[float, float]:
    """Per axis (x, y), the variance the director's placements of ball `name` should show, m^2.

    The scenario's variance truncated to the usable table top about the
    nominal position at `step` (ignoring the rare overlap rejections).
    """
    obj = next(o for o in scenario.objects if o.name == name)
    sigma = math.sqrt(relocation_variance_m2(obj))
    top = table_top(scenario)
    if top is None:
        return (sigma * sigma,) * 2
    lo, hi = top.usable(ball_radius(obj))
    p = nominal_position(obj, step)
    return tuple(truncated_normal_variance(sigma, lo[k] - p[k], hi[k] - p[k]) for k in range(2))


#: The robot's rest posture between actions: every resource at its home
#: position (`dexter_drake.resources`), the hands preshaped like REACHTOUCH's
#: start (`diagrams.schema.HAND_PRESHAPE`) when a REACHTOUCH is explored.
def rest_posture(resources: dict, preshape_hands: Sequence[float] | None) -> dict[str, np.ndarray]:
    """{resource name: q at rest} (rad)."""
    out = {}
    for name, res in resources.items():
        q = preshape_hands if (preshape_hands is not None and name.endswith("_hand")) else res.home
        out[name] = np.asarray(q, float)
    return out
