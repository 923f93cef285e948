"""Schema executions on the simulated station: wall time, simulated time, real-time factor.

Rows: per schema execution (SEARCHTRACK from blind starts; REACHTOUCH, with the
shipped learned policy, on two reachable placements and on a ball beyond
reach), the wall time, the
simulated time and their ratio (the real-time factor during the execution),
with the outcome in the row's name; and the cost of the decision machine
alone (`schema_step`, no Drake). The aim for REACHTOUCH is under 2 s of wall
time on one core.
"""

from __future__ import annotations

import time

import numpy as np


def _execution_rows(name: str, results) -> list[dict]:
    wall = np.array([r.wall_s for r in results])
    sim = np.array([r.duration_s for r in results])
    outcomes = ",".join(sorted({r.outcome.value for r in results}))
    rows = [
        {"name": f"{name} wall time ({outcomes})", "value": float(wall.mean()), "unit": "s",
         "target": "<= 2" if name.startswith("REACHTOUCH") else None},
        {"name": f"{name} simulated time ({outcomes})", "value": float(sim.mean()), "unit": "s"},
        {"name": f"{name} real-time factor", "value": float(sim.sum() / wall.sum()), "unit": "x"},
    ]
    return [{k: v for k, v in r.items() if v is not None} for r in rows]


def run(quick: bool) -> list[dict]:
    from dexter_drake.diagrams.schema_runs import RobotSchemaRunner
    from dexter_drake.policy_io import load_shipped_policy
    from dexter_drake.schema import SEARCHTRACK
    from dexter_drake.schema_learning import LearningParams, new_learner, schema_step, start_execution

    n = 1 if quick else 3
    rows: list[dict] = []
    st = RobotSchemaRunner(load_shipped_policy("SEARCHTRACK"), "green", "table")
    rng = np.random.default_rng(1)
    results = [st.run(head=[float(rng.uniform(-1.2, 1.2)), float(rng.uniform(0.15, 0.4))]) for _ in range(n)]
    rows += _execution_rows("SEARCHTRACK(green), blind start", results)

    rt = RobotSchemaRunner(load_shipped_policy("REACHTOUCH"), "red", "station")
    # Two reachable placements: the scenario's own, and one near a placement where an
    # earlier measurement succeeded (the outcome is sensitive to millimetres of placement:
    # docs/schemas.md). Executions are deterministic: repeats of one placement agree.
    rows += _execution_rows("REACHTOUCH(red), ball at (0.50, 0.22)",
                            [rt.run(placement=[0.5, 0.22, 0.79]) for _ in range(n)])
    rows += _execution_rows("REACHTOUCH(red), ball at (0.49, 0.15)",
                            [rt.run(placement=[0.488, 0.151, 0.79]) for _ in range(n)])
    rows += _execution_rows("REACHTOUCH(red), beyond reach",
                            [rt.run(placement=[0.95, 0.0, 0.79]) for _ in range(n)])

    # The decision machine alone: one observation per call, no Drake.
    params = LearningParams()
    learner = new_learner(SEARCHTRACK, params)
    run_state = start_execution(SEARCHTRACK, 1, 0.0)
    keys = ["XX", "0-", "0-", "00", "00"] * 2000
    start = time.perf_counter()
    for k, key in enumerate(keys):
        run_state = schema_step(SEARCHTRACK, learner, run_state, key, 0.04 * k, params,
                                learn=True, explore=True, seed=0)
        if not run_state.running:
            run_state = start_execution(SEARCHTRACK, run_state.episode + 1, 0.04 * k)
    rows.append({"name": "schema_step per observation", "value": (time.perf_counter() - start) / len(keys) * 1e6,
                 "unit": "us"})
    return rows
