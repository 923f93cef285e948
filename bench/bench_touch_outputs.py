"""Issue 14: REACHTOUCH(red) with the plant's output ports sampled and live.

REACHTOUCH with the shipped learned policy on the station scenario, from the red
placements of `tests/test_schema_sim.py` (x 0.42-0.60 m, |y| 0.12-0.30 m, drawn from
`SEEDS` as the test draws them, `PER_SEED` each), with Drake's sampled output ports
(the load cells read the last step's contact forces; before the ninth session) and with
live ones (the forces at the current state and inputs; today's default). Rows per
configuration and seed: successes with the expected arm, and the placements that fail;
per configuration the total with its 95 % Wilson interval and the CPU seconds.
DEFAULT = False: about fifteen CPU minutes; `python -m bench.run --only touch_outputs`.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

DEFAULT = False
SEEDS = (4, 100, 101)
PER_SEED = 30
CONFIGS = (("sampled output ports (before)", True), ("live output ports (now)", False))


def placements(seed: int, n: int) -> list[list[float]]:
    """The schema test's draw: `n` reachable red placements from `seed`, m."""
    rng = np.random.default_rng(seed)
    return [[float(rng.uniform(0.42, 0.6)), float(rng.choice([-1, 1]) * rng.uniform(0.12, 0.3)), 0.79]
            for _ in range(n)]


def run(quick: bool) -> list[dict]:
    from bench.bench_physics_behaviour import wilson
    from dexter_drake.diagrams.schema_runs import RobotSchemaRunner
    from dexter_drake.policy_io import load_shipped_policy
    from dexter_drake.schema import Outcome
    from dexter_drake.scenario import resolve_scenario

    seeds, per_seed = (SEEDS[:1], 2) if quick else (SEEDS, PER_SEED)
    rows = []
    for label, sampled in CONFIGS:
        scenario = dataclasses.replace(resolve_scenario("station"), sampled_output_ports=sampled)
        runner = RobotSchemaRunner(load_shipped_policy("REACHTOUCH"), "red", scenario)
        cpu, total, n = time.process_time(), 0, 0
        for seed in seeds:
            ok, failing = 0, []
            for placement in placements(seed, per_seed):
                result = runner.run(placement=placement)
                expected = "left_arm" if placement[1] > 0 else "right_arm"
                if result.outcome == Outcome.SUCCESS and result.arm == expected:
                    ok += 1
                else:
                    failing.append([round(v, 3) for v in placement[:2]])
            rows.append({"name": f"{label}: seed {seed}: successes", "value": ok, "unit": f"of {per_seed}",
                         "failing_placements_xy_m": failing})
            total, n = total + ok, n + per_seed
        low, high = wilson(total, n)
        rows.append({"name": f"{label}: successes, all seeds", "value": total, "unit": f"of {n}",
                     "wilson_95": [round(low, 3), round(high, 3)]})
        rows.append({"name": f"{label}: CPU seconds", "value": round(time.process_time() - cpu, 1), "unit": "s"})
    return rows
