"""The exploration program at scale (issue 15): cost per action and habituation against the
number of objects, 2 to 8, in the sampled world.

The scene is `many-objects` cut to its first k balls (and their REACHTOUCH behaviours), so
the program's state space is 4^k predicate states. Rows per k:

* cost per action of the plain numpy loop and of the Drake Diagram (process time; a shared
  machine is noisy, so compare rows of one run, and the ratio to k = 2 of the same run);
* the habituation step of the mean reward over the trials (none: `actions`), the distinct
  predicate states visited per trial and the share of decisions taken in a state the trial
  had not met before (the tabular program's Q row there is its initial value), for each
  `q_form` of the explorer ("joint": one Q table over the whole predicate state; "factored":
  one per model's predicate, summed).

    python -m bench.run --only scaling [--quick]
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from bench.plain_loop import run_trial_plain
from dexter_drake.app.metrics import habituation_step
from dexter_drake.app.run_config import explorer_config
from dexter_drake.diagrams.sampled_exploration import run_trial
from dexter_drake.sampled_world import paper_calibration
from dexter_drake.scenario import Scenario, resolve_scenario

OBJECTS = range(2, 9)


def first_balls(scenario: Scenario, k: int) -> Scenario:
    """`scenario` with its table and first k balls, and their behaviours."""
    balls = [o for o in scenario.objects if o.shape == "ball"][:k]
    keep = {o.colour for o in balls}
    return dataclasses.replace(
        scenario, name=f"{scenario.name}-{k}", objects=[o for o in scenario.objects if o.shape != "ball"] + balls,
        behaviours=[b for b in scenario.behaviours if b[b.index("(") + 1:-1] in keep])


def _cost(fn, trials: int, actions: int) -> float:
    start = time.process_time()
    for t in range(trials):
        fn(t)
    return (time.process_time() - start) / (trials * actions)


def _novelty(predicates: np.ndarray) -> tuple[int, float]:
    """Distinct predicate states visited, and the share of steps in a state new to the trial."""
    seen, new = set(), 0
    for row in map(tuple, predicates):
        new += row not in seen
        seen.add(row)
    return len(seen), new / len(predicates)


def run(quick: bool) -> list[dict]:
    base = resolve_scenario("many-objects")
    cal = paper_calibration()
    actions = 100
    timing_trials, trials = (2, 4) if quick else (6, 20)
    rows, cost = [], {}
    for k in OBJECTS:
        scenario = first_balls(base, k)
        config, model_config = explorer_config(scenario)
        run_trial(scenario, cal, config, model_config, 0, 0, 5)  # warm-up
        plain = _cost(lambda t: run_trial_plain(scenario, cal, config, model_config, 1, t, actions),
                      timing_trials, actions)
        diagram = _cost(lambda t: run_trial(scenario, cal, config, model_config, 1, t, actions),
                        timing_trials, actions)
        cost[k] = (plain, diagram)
        rows.append({"name": f"{k} objects: plain loop per action", "value": plain * 1e6, "unit": "us",
                     "baseline": cost[2][0] * 1e6, "ratio": plain / cost[2][0]})
        rows.append({"name": f"{k} objects: Diagram per action", "value": diagram * 1e6, "unit": "us",
                     "baseline": cost[2][1] * 1e6, "ratio": diagram / cost[2][1]})
        for form in ("joint", "factored"):
            cfg = dataclasses.replace(config, q_form=form)
            results = [run_trial(scenario, cal, cfg, model_config, 0, t, actions) for t in range(trials)]
            h = habituation_step(np.mean([r.reward for r in results], axis=0))
            visited = [_novelty(r.predicates) for r in results]
            rows.append({"name": f"{k} objects, {form}: habituation step", "unit": "action",
                         "value": actions if h is None else h})
            rows.append({"name": f"{k} objects, {form}: states visited per trial", "unit": "states",
                         "value": float(np.mean([v[0] for v in visited])), "baseline": 4.0 ** k})
            rows.append({"name": f"{k} objects, {form}: decisions in a new state", "unit": "share",
                         "value": float(np.mean([v[1] for v in visited]))})
    return rows
