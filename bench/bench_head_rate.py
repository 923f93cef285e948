"""The head layer's control period on the schema bench: 25 Hz (0.04 s) against 10 Hz (0.1 s).

The head's track integrates the centroid of a camera image that changes at the
camera rate (10 Hz). At 25 Hz each image is integrated two or three times; at
the camera rate once, 2 ms after it is sampled. Which is better is measured
here on the schema bench the experiments use (the shipped SEARCHTRACK policy on
the table scenario, the same blind starts as bench_schema, and REACHTOUCH(red)
on the station at the bench's two reachable placements), changing only
`control.head.period` and `control.head.offset` (docs/control_basis.md, "Rates").

Per setting: SEARCHTRACK(green) on the table (an extended blob) and SEARCHTRACK(red)
on the station (a compact ball) from the same blind starts: successes, mean
simulated time to the end, the track error |u - c| (px, left image) at the end
and its overshoot (see `_searchtrack`); REACHTOUCH(red)'s outcomes at the
bench's two placements. DEFAULT = False: about 15 minutes on one shared core.

    python -m bench.run --only head_rate
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from pydrake.systems.analysis import Simulator

from dexter_drake import perception as P
from dexter_drake.diagrams.schema import make_schema_station
from dexter_drake.diagrams.schema_runs import RobotSchemaRunner, SchemaExecutor, prepare_start
from dexter_drake.policy_io import load_shipped_policy
from dexter_drake.scenario import resolve_scenario

DEFAULT = False

#: (label, head period s, head offset s, perception offset s)
SETTINGS = (("25 Hz", 0.04, 0.0, 0.0), ("10 Hz +2 ms", 0.1, 0.002, 0.001))


def _with_head(scenario, period: float, offset: float, perception_offset: float):
    head = dataclasses.replace(scenario.control.head, period=period, offset=offset,
                               perception_offset=perception_offset)
    return dataclasses.replace(scenario, control=dataclasses.replace(scenario.control, head=head))


def _searchtrack(scenario, colour: str, starts) -> dict:
    """SEARCHTRACK(colour) from each head start: outcome, simulated time, the track error
    |u - c| (left image, px) sampled every 20 ms, its value at the end and its overshoot
    (the largest rise above its running minimum once the stimulus is seen: a track that
    passes the centre and comes back shows it, a monotone one gives ~0)."""
    policy = load_shipped_policy("SEARCHTRACK")
    ss = make_schema_station(scenario, "SEARCHTRACK", colour, policy.learner, policy.params)
    centre = ss.station.info.cameras["left_camera"].pinhole.principal_point
    out = {"success": 0, "duration": [], "final_error": [], "overshoot": []}
    for head in starts:
        simulator = Simulator(ss.diagram)
        simulator.set_target_realtime_rate(0.0)
        context = simulator.get_mutable_context()
        prepare_start(ss, context, 0, 1, head=head)
        simulator.Initialize()
        executor = SchemaExecutor(simulator, ss.policy, ss.diagram.GetInputPort("run"), poll=0.02)
        episode = executor.start(1)
        errors = []
        t0 = context.get_time()
        while True:
            run = executor.advance()
            sub = ss.perception.GetMyContextFromRoot(context)
            blob = np.asarray(ss.perception.GetOutputPort("left_blob").Eval(sub))
            if blob[P.BLOB_FOUND] > 0.5:
                errors.append(float(np.linalg.norm(blob[P.BLOB_U:P.BLOB_V + 1] - centre)))
            if run.episode == episode and not run.running and run.outcome is not None:
                break
            if context.get_time() - t0 > 30.0:
                break
        run = executor.run_state()
        out["success"] += int(run.outcome is not None and run.outcome.value == "success")
        out["duration"].append(context.get_time() - t0)
        if errors:
            e = np.asarray(errors)
            out["final_error"].append(float(e[-1]))
            out["overshoot"].append(float(np.max(e - np.minimum.accumulate(e))))
    return out


def _reachtouch(scenario, placements) -> list[str]:
    runner = RobotSchemaRunner(load_shipped_policy("REACHTOUCH"), "red", scenario)
    return [runner.run(placement=p).outcome.value for p in placements]


def _finite(rows: list[dict]) -> list[dict]:
    """Rows with a measured value (a mean over no samples is left out, not NaN)."""
    out = [r for r in rows if not (isinstance(r["value"], float) and not np.isfinite(r["value"]))]
    for r in out:
        print(f"{r['name']}: {r['value']} {r['unit']}", file=sys.stderr, flush=True)
    return out


def run(quick: bool) -> list[dict]:
    rng = np.random.default_rng(1)
    n = 2 if quick else 4
    starts = [[float(rng.uniform(-1.2, 1.2)), float(rng.uniform(0.15, 0.4))] for _ in range(n)]
    placements = [[0.5, 0.22, 0.79], [0.488, 0.151, 0.79]]
    rows = []
    for label, period, offset, p_offset in SETTINGS:
        for scenario, colour in (("table", "green"), ("station", "red")):
            st = _searchtrack(_with_head(resolve_scenario(scenario), period, offset, p_offset), colour, starts)
            name = f"SEARCHTRACK({colour}) on {scenario} {label}"
            rows += _finite([
                {"name": f"{name}: successes of {n} blind starts", "value": st["success"], "unit": ""},
                {"name": f"{name}: simulated time (mean)", "value": float(np.mean(st["duration"])), "unit": "s"},
                {"name": f"{name}: track error at the end (mean)",
                 "value": float(np.mean(st["final_error"])) if st["final_error"] else float("nan"), "unit": "px"},
                {"name": f"{name}: overshoot (mean)",
                 "value": float(np.mean(st["overshoot"])) if st["overshoot"] else float("nan"), "unit": "px"},
                {"name": f"{name}: overshoot (largest)",
                 "value": float(np.max(st["overshoot"])) if st["overshoot"] else float("nan"), "unit": "px"},
            ])
        if not quick:
            outcomes = _reachtouch(_with_head(resolve_scenario("station"), period, offset, p_offset), placements)
            rows += _finite([{"name": f"REACHTOUCH(red) {label}: outcomes at the bench's two placements",
                              "value": ",".join(outcomes), "unit": ""}])
    return rows
