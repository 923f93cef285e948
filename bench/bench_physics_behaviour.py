"""Issue 14's behaviour check: the same robot trials before and after the speed-ups.

For each experiment (table, three-objects, novel-surprise) one trial of `ACTIONS`
actions (seed 0, trial 0) runs in the first, the last but one and the last
configuration of `bench.physics_configs.CONFIGS` (before issue 14, the eighth
session's, and today's defaults). Rows per behaviour and configuration: executions,
the MMI success rate with its 95 % Wilson interval, and the share of steps whose
context had the behaviour's features defined; plus the wall, CPU and simulated seconds
per action. The configurations choose the same actions until their outcomes
differ (the explorer's draws are keyed by seed, trial and step), so the rates
compare like with like. Trials run in parallel processes (one per core).
DEFAULT = False: about 40 CPU minutes; run with `python -m bench.run --only physics_behaviour`.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor

DEFAULT = False
EXPERIMENTS = ("table", "three-objects", "novel-surprise")
ACTIONS = 40


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95 % Wilson score interval of a binomial rate (nan, nan for n = 0)."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def _trial(job: tuple[str, str, dict, int]) -> dict:
    from bench.bench_physics import _spec
    from bench.physics_configs import build_options
    from dexter_drake.diagrams.exploration import build_exploration, run_physics_trial

    experiment, label, overrides, actions = job
    spec = _spec(actions, overrides=overrides, experiment=experiment)
    cpu = time.process_time()
    built = build_exploration(spec.scenario, spec.calibration, spec.config, spec.model_config, spec.seed, 0,
                              **build_options(overrides))
    t = run_physics_trial(spec.scenario, spec.calibration, spec.config, spec.model_config, spec.seed, 0, actions,
                          built=built)
    cpu = time.process_time() - cpu
    names = list(spec.config.actions)
    per = {}
    for i, name in enumerate(names):
        executed = [o for o in t.outcomes if o.action == i]
        ok = sum(bool(o.success) for o in executed)
        defined = sum(bool(o.defined[i]) for o in t.outcomes if len(o.defined) > i)
        per[name] = {"executions": len(executed), "successes": ok,
                     "defined_share": defined / max(len(t.outcomes), 1)}
    return {"experiment": experiment, "config": label, "actions": actions,
            "wall_per_action": t.wall_s / actions, "cpu_per_action": cpu / actions,
            "sim_per_action": t.sim_s / actions, "behaviours": per,
            "sequence": [(int(o.action), bool(o.success)) for o in t.outcomes]}


def run(quick: bool) -> list[dict]:
    from bench.physics_configs import CONFIGS

    # before issue 14, the eighth session's (the action cycle), today's (live plant outputs)
    return compare(EXPERIMENTS, (CONFIGS[0], CONFIGS[-2], CONFIGS[-1]), 4 if quick else ACTIONS)


def compare(experiments, configs, actions: int) -> list[dict]:
    """Rows comparing one trial of each experiment in each of `configs` ((label,
    overrides) pairs, oldest first) with the one before it, run two at a time."""
    jobs = [(e, label, overrides, actions) for e in experiments for label, overrides in configs]
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_trial, jobs))
    rows = []
    for e in experiments:
        trials = [next(r for r in results if r["experiment"] == e and r["config"] == label)
                  for label, _ in configs]
        for before, now in zip(trials, trials[1:]):
            against = "" if len(configs) == 2 else f" ({now['config']} against {before['config']})"
            for key, unit in (("wall_per_action", "s"), ("cpu_per_action", "s"), ("sim_per_action", "s")):
                rows.append({"name": f"{e}: {key.replace('_', ' ')}{against}", "value": now[key], "unit": unit,
                             "baseline": before[key], "ratio": now[key] / before[key]})
            same = sum(a == b for a, b in zip(before["sequence"], now["sequence"]))
            rows.append({"name": f"{e}: steps with the same action and outcome{against}", "value": same,
                         "unit": f"of {actions}"})
        for r in trials:
            for name, b in r["behaviours"].items():
                lo, hi = wilson(b["successes"], b["executions"])
                rate = b["successes"] / b["executions"] if b["executions"] else None  # JSON: no NaN
                rows.append({"name": f"{e}, {r['config']}: {name} MMI success rate "
                                     f"({b['successes']}/{b['executions']}, 95 % CI [{lo:.2f}, {hi:.2f}])",
                             "value": rate, "unit": "rate"})
                rows.append({"name": f"{e}, {r['config']}: {name} features defined",
                             "value": b["defined_share"], "unit": "share of steps"})
    return rows
