"""The scenario director's law: where each object is before each action.

Between two actions of a model exploration program the director resets the
scene (paper, Sec. IV-A): every ball is relocated about its nominal position
with the scenario's `relocation_variance`, an object is placed once
`appears_after` actions have been taken (before that it is parked out of
view), `displacements` move the nominal position, and the robot goes back to
rest. This module is that law as plain functions of (scenario, step, seed,
trial); `dexter_drake.systems.scenario_director` applies it to a live Drake
Context.

One relocation law for both worlds: `dexter_drake.sampled_world.relocated_position`
(the sampled world's law, the same random streams): a draw that would put the
ball's centre beyond the table's usable top (the top shrunk by the radius) is
drawn again from `rng_stream(seed, trial, step, RNG_REDRAW, index, attempt)`.
Physics adds what the sampled world can ignore:

* a ball rests *on* the table: its centre is at the top face's height plus its
  radius (touching, not interpenetrating) and at zero velocity (a sphere
  released at rest on a level table stays there);
* a draw into a ball already placed is drawn again, continuing the same
  attempts. Placement on a rectangle is a product of per-axis truncations, so the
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

from dexter_drake.sampled_world import (DEFAULT_BALL_RADIUS, MAX_ATTEMPTS, RNG_REDRAW,  # noqa: F401
                                        TableTop, ball_radius, nominal_position, object_present,
                                        relocated_position, relocates, relocation_variance_m2, table_top)
from dexter_drake.scenario import Scenario

#: Clearance between a resting ball and the table top, m: zero, the sphere
#: touches the top; point contact then carries its weight with a penetration
#: of a few micrometres.
REST_CLEARANCE = 0.0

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
        attempt = 0
        while True:
            # The shared law: the first draw from `attempt` on that lies on the table.
            p, attempt, clamped = relocated_position(obj, index, step, seed, trial, top, attempt, max_attempts)
            if clamped or all(np.linalg.norm(p[:2] - q[:2]) >= r + rq for q, rq in placed):
                break
            attempt += 1  # overlaps a ball already placed: the director's own redraw
            if attempt >= max_attempts or not relocates(obj):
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
