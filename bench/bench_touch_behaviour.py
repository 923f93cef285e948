"""Issue 14: the exploration's behaviour with the touch landing change (bench_touch_step).

One three-objects robot trial of `ACTIONS` actions (seed 0, trial 0, cameras
rendered on demand) with the control block before the change
(`bench_touch_step.before`) and with the shipped one, run one after the other in
this process. Rows per configuration and behaviour: executions, the MMI success
rate with its 95 % Wilson interval (`bench_physics_behaviour.wilson`), the share
of steps whose context had the behaviour's features defined; and the simulated
and CPU seconds per action. The explorer's draws are keyed by seed, trial and
step, so the two trials choose the same actions until an outcome differs.
DEFAULT = False: about eight CPU minutes; `python -m bench.run --only touch_behaviour`.
"""

from __future__ import annotations

import dataclasses
import math
import time

DEFAULT = False
EXPERIMENT = "three-objects"
ACTIONS = 40


def trial(experiment: str, actions: int, arm_change) -> dict:
    """One physics trial of `experiment` with `arm_change` applied to its control.arm block."""
    from dexter_drake.app.run_config import prepare
    from dexter_drake.diagrams.exploration import run_physics_trial
    from dexter_drake.scenario import resolve_scenario, shipped_scenario_path

    spec = prepare(experiment, resolve_scenario(experiment), str(shipped_scenario_path(experiment)), 0,
                   actions).spec
    sc = spec.scenario
    sc = dataclasses.replace(sc, control=dataclasses.replace(sc.control, arm=arm_change(sc.control.arm)))
    cpu = time.process_time()
    t = run_physics_trial(sc, spec.calibration, spec.config, spec.model_config, spec.seed, 0, actions)
    cpu = time.process_time() - cpu
    per = {}
    for i, name in enumerate(spec.config.actions):
        executed = [o for o in t.outcomes if o.action == i]
        per[name] = {"executions": len(executed), "successes": sum(bool(o.success) for o in executed),
                     "defined_share": sum(bool(o.defined[i]) for o in t.outcomes if len(o.defined) > i)
                     / max(len(t.outcomes), 1)}
    return {"cpu_per_action": cpu / actions, "sim_per_action": t.sim_s / actions, "behaviours": per,
            "sequence": [(int(o.action), bool(o.success)) for o in t.outcomes]}


def run(quick: bool) -> list[dict]:
    from bench.bench_physics_behaviour import wilson
    from bench.bench_touch_step import before

    actions = 4 if quick else ACTIONS
    results = {label: trial(EXPERIMENT, actions, change)
               for label, change in (("before", before), ("now", lambda arm: arm))}
    rows = []
    for key in ("sim_per_action", "cpu_per_action"):
        rows.append({"name": f"{EXPERIMENT}: {key.replace('_', ' ')}", "value": results["now"][key],
                     "unit": "s", "baseline": results["before"][key],
                     "ratio": results["now"][key] / results["before"][key]})
    same = sum(a == b for a, b in zip(results["before"]["sequence"], results["now"]["sequence"]))
    rows.append({"name": f"{EXPERIMENT}: steps with the same action and outcome", "value": same,
                 "unit": f"of {actions}"})
    for label, r in results.items():
        for name, b in r["behaviours"].items():
            lo, hi = wilson(b["successes"], b["executions"])
            rate = b["successes"] / b["executions"] if b["executions"] else math.nan
            rows.append({"name": f"{EXPERIMENT}, {label}: {name} MMI success rate "
                                 f"({b['successes']}/{b['executions']}, 95 % CI [{lo:.2f}, {hi:.2f}])",
                         "value": rate, "unit": "rate"})
            rows.append({"name": f"{EXPERIMENT}, {label}: {name} features defined",
                         "value": b["defined_share"], "unit": "share of steps"})
    return rows
