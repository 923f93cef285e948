"""Issue 14: the simulated time a REACHTOUCH takes, before and after the landing change.

REACHTOUCH with the shipped learned policy on the station scenario, for each ball
from `PER_BALL` placements drawn over its three-objects relocation spread (red
1 cm, yellow 5 cm, blue 25 cm per axis, `placements`), REACHTOUCH(red) from the
four placements of the earlier step-limit bench (`EARLIER`), and REACHTOUCH(green) on
the `table` scenario (the table touch), in two configurations of `control.arm`
built in one run:

* "before": the control block as it was until the seventh session: reach gain
  0.3 and step 0.02 rad, a finger in its guarded move stepping 0.03 rad per period
  like every other touch joint, closing lever 5 mm;
* "now": the shipped defaults (`control_config.ArmControl`).

Rows: per run the outcome, simulated seconds and the predicate states visited
with the simulated time in each; per configuration the successes, the mean and
median simulated seconds of a success and of its two phases (reach: start to the
first fingertip contact, the first state whose touch predicate is 0 or 1; touch:
from there to the end), and the CPU seconds. DEFAULT = False: about five CPU minutes;
`python -m bench.run --only touch_step`.
"""

from __future__ import annotations

import time

import numpy as np
from bench import physics_configs

DEFAULT = False
PER_BALL = 4
BALLS = ("red", "yellow", "blue")
#: The red placements of this bench's first version (the touch step-limit measurement).
EARLIER = ([0.5, 0.22, 0.79], [0.488, 0.151, 0.79], [0.55, 0.3, 0.79], [0.45, 0.1, 0.79])

def before(scenario):
    """`scenario` with the control fields of before this change (`physics_configs.TOUCH_BEFORE`)."""
    return physics_configs.apply(scenario, physics_configs.TOUCH_BEFORE)


def placements(colour: str, n: int) -> list[list[float]]:
    """`n` seeded placements of the `colour` ball: its nominal position plus a Gaussian
    of its three-objects spread per horizontal axis, on the table's usable top and
    at least 10 cm from the other balls' nominal positions (redrawn otherwise)."""
    from dexter_drake.scenario import resolve_scenario

    sc = resolve_scenario("three-objects")
    balls = {o.colour: o for o in sc.objects if o.shape == "ball"}
    table = next(o for o in sc.objects if o.shape == "table")
    ball = balls[colour]
    radius = ball.size[0]
    lo = np.asarray(table.position[:2]) - 0.5 * np.asarray(table.size[:2]) + radius
    hi = np.asarray(table.position[:2]) + 0.5 * np.asarray(table.size[:2]) - radius
    others = [np.asarray(o.position[:2]) for c, o in balls.items() if c != colour]
    rng = np.random.default_rng(1400 + BALLS.index(colour))
    out = []
    while len(out) < n:
        xy = np.asarray(ball.position[:2]) + rng.normal(0.0, ball.relocation_variance, 2)
        if np.all(xy >= lo) and np.all(xy <= hi) and all(np.linalg.norm(xy - p) >= 0.1 for p in others):
            out.append([round(float(xy[0]), 3), round(float(xy[1]), 3), float(ball.position[2])])
    return out


def phases(result) -> tuple[float, float]:
    """(reach, touch) simulated seconds of an execution: start to the first state with
    a fingertip in contact (touch predicate 0 or 1), and from there to the end."""
    t, reach = 0.0, None
    for tr in result.transitions:
        t += tr.duration
        if reach is None and tr.next_state[-1] in "01":
            reach = t
    reach = result.duration_s if reach is None else reach
    return reach, result.duration_s - reach


def run(quick: bool) -> list[dict]:
    from dexter_drake.diagrams.schema_runs import RobotSchemaRunner
    from dexter_drake.policy_io import load_shipped_policy

    from dexter_drake.scenario import resolve_scenario

    policy = load_shipped_policy("REACHTOUCH")
    n = 1 if quick else PER_BALL
    jobs = ([("station", "red", p) for p in EARLIER[:n]] + [("station", c, p) for c in BALLS for p in placements(c, n)]
            + [("table", "green", None)])
    rows = []
    for label, change in (("before", before), ("now", lambda scenario: scenario)):
        cpu = time.process_time()
        outcomes = []
        runners = {}
        for scenario_name, colour, placement in jobs:
            if (scenario_name, colour) not in runners:
                sc = change(resolve_scenario(scenario_name))
                runners[(scenario_name, colour)] = RobotSchemaRunner(policy, colour, sc)
            r = runners[(scenario_name, colour)].run(placement=placement)
            reach, touch = phases(r)
            outcomes.append((r, reach, touch))
            where = "the table" if placement is None else f"({placement[0]:.3f}, {placement[1]:.3f})"
            states = " ".join(f"{t.state}->{t.next_state} {t.duration:.2f} s" for t in r.transitions)
            rows.append({"name": f"{label}: REACHTOUCH({colour}) at {where}: {r.outcome.value} via {states}",
                         "value": round(r.duration_s, 3), "unit": "s simulated",
                         "reach_s": round(reach, 3), "touch_s": round(touch, 3)})
        cpu = time.process_time() - cpu
        ok = [(r, a, b) for r, a, b in outcomes if r.outcome.value == "success"]
        rows.append({"name": f"{label}: successes", "value": len(ok), "unit": f"of {len(outcomes)}"})
        for colour in (*BALLS, "green"):
            mine = [r for r, _, _ in outcomes if r.schema == f"REACHTOUCH({colour})"]
            rows.append({"name": f"{label}: REACHTOUCH({colour}) successes", "value":
                         sum(r.outcome.value == "success" for r in mine), "unit": f"of {len(mine)}"})
        if ok:
            for key, k in (("simulated seconds of a success", 0), ("reach phase of a success", 1),
                           ("touch phase of a success", 2)):
                values = [r.duration_s if k == 0 else (a if k == 1 else b) for r, a, b in ok]
                for stat in ("mean", "median"):
                    rows.append({"name": f"{label}: {stat} {key}", "unit": "s simulated",
                                 "value": round(float(getattr(np, stat)(values)), 3)})
        rows.append({"name": f"{label}: simulated seconds, all runs", "value":
                     round(sum(r.duration_s for r, _, _ in outcomes), 3), "unit": "s simulated"})
        rows.append({"name": f"{label}: CPU seconds, all runs", "value": round(cpu, 1), "unit": "s CPU"})
    return rows
