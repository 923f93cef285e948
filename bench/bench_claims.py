"""The cost of `dexter-drake claims` in sampled mode: 10 seeds x 25 trials x 100 actions of all
three experiments on one core (issue 12's target: at most 2 minutes), wall and CPU time.

CPU time (process time) is the figure to compare with the target on a shared machine; the wall
time there depends on the other load. Quick: 3 seeds.
"""

from __future__ import annotations

import time


def run(quick: bool) -> list[dict]:
    from dexter_drake.app.claims import run_claims
    from dexter_drake.app.run_config import EXPERIMENTS

    seeds = list(range(3 if quick else 10))
    wall, cpu = time.perf_counter(), time.process_time()
    run_claims(EXPERIMENTS, seeds, "sampled", 25, 100, jobs=1, show_progress=False)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    label = f"claims, {len(seeds)} seeds x 25 x 100, all experiments, --jobs 1"
    return [{"name": f"{label}, CPU", "value": cpu, "unit": "s", "target": "<= 120" if not quick else None},
            {"name": f"{label}, wall", "value": wall, "unit": "s"}]
