"""Benchmark of issue 5: the three experiments in the sampled world, and the Diagram's overhead.

Rows:
* wall time of all three experiments (25 trials x 100 actions each) with
  --jobs 1 and --jobs 2 (aim: under 10 s; --jobs 2 at least 1.7x faster);
* cost per action of the Drake-Diagram explorer against `dexter_drake.exploration_loop`,
  the same algorithm in a plain numpy loop (aim: within 3x).

Wall times on a shared machine vary; the numbers are what this run measured.
"""

from __future__ import annotations

import time

from dexter_drake.app.reproduce import reproduce
from dexter_drake.app.run_config import EXPERIMENTS, explorer_config
from dexter_drake.sampled_world import paper_calibration
from dexter_drake.scenario import resolve_scenario


def _per_action(fn, trials: int, actions: int) -> float:
    start = time.perf_counter()
    for t in range(trials):
        fn(t)
    return (time.perf_counter() - start) / (trials * actions)


def run(quick: bool) -> list[dict]:
    from dexter_drake.exploration_loop import run_trial_plain
    from dexter_drake.diagrams.sampled_exploration import run_trial

    trials, actions = (6, 100) if quick else (25, 100)
    rows = []
    times = {}
    for jobs in (1, 2):
        start = time.perf_counter()
        reproduce(EXPERIMENTS, trials=trials, actions=actions, seed=0, jobs=jobs, show_progress=False)
        times[jobs] = time.perf_counter() - start
        rows.append({"name": f"three experiments {trials}x{actions}, --jobs {jobs}", "value": times[jobs],
                     "unit": "s", "target": "< 10" if not quick else None})
    rows.append({"name": "--jobs 2 speed-up over --jobs 1", "value": times[1] / times[2], "unit": "x",
                 "baseline": times[1], "ratio": times[1] / times[2], "target": ">= 1.7"})

    scenario = resolve_scenario("three-objects")
    config, model_config = explorer_config(scenario)
    cal = paper_calibration()
    n = 4 if quick else 12
    run_trial(scenario, cal, config, model_config, 0, 0, 10)  # warm-up (imports, caches)
    diagram = _per_action(lambda t: run_trial(scenario, cal, config, model_config, 1, t, actions), n, actions)
    plain = _per_action(lambda t: run_trial_plain(scenario, cal, config, model_config, 1, t, actions), n, actions)
    rows.append({"name": "plain numpy loop, per action", "value": plain * 1e3, "unit": "ms",
                 "target": "<= 0.2 (issue 15)"})
    rows.append({"name": "Drake Diagram explorer, per action", "value": diagram * 1e3, "unit": "ms",
                 "baseline": plain * 1e3, "ratio": diagram / plain,
                 "target": "ratio <= 3; <= 0.5 (issue 15)"})
    return rows
