"""The headline figures of a run (`summary.json`), computed from its trials' arrays."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np

from dexter_drake.app.run_config import PAPER
from dexter_drake import claims as registry
from dexter_drake.claims import HABITUATION_LEVEL, habituation_step, overtake_step  # noqa: F401 (re-exported)
from dexter_drake.claims_stats import evaluate
from dexter_drake.step_curves import StepCurves, step_curves


def _r(x: float) -> float | None:
    """Fixed float formatting: 6 decimals, NaN -> None (byte-stable JSON)."""
    x = float(x)
    return None if not math.isfinite(x) else round(x, 6)


def summarise(experiment: str, mode: str, seed: int, actions: int, names: Sequence[str],
              results: list[dict[str, np.ndarray]], paper: Mapping | None = None) -> dict:
    """The summary.json dictionary of one run (fields of issue 5, plus headline checks)."""
    n = len(names) - 1
    curves = step_curves(results, n, HABITUATION_LEVEL)  # in chunks; binned if long
    fqe = np.stack([r["first_quiescence_execution"] for r in results])
    fqs = np.stack([r["first_quiescence_step"] for r in results])
    sqe = np.stack([r["settled_quiescence_execution"] for r in results])
    exe = np.stack([r["executions"] for r in results])
    summary: dict[str, Any] = {
        "experiment": experiment, "mode": mode, "trials": len(results), "actions": int(actions),
        "seed": int(seed), "action_names": list(names),
        **_curve_fields(curves, names),
        "actions_before_quiescence": {}, "quiescence_step": {}, "quiesced_trials": {},
        "actions_before_settled_quiescence": {}, "mean_executions": {},
        "habituation_step": curves.habituation_step,
    }
    if curves.bin > 1:  # a format field only where the curves are binned (older readers: 1)
        summary["curve_bin"] = curves.bin
    for i in range(n):
        done = fqe[:, i] >= 0
        summary["quiesced_trials"][names[i]] = int(done.sum())
        summary["actions_before_quiescence"][names[i]] = _r(fqe[done, i].mean()) if done.any() else None
        summary["quiescence_step"][names[i]] = _r(fqs[done, i].mean()) if done.any() else None
        settled = sqe[:, i] >= 0
        summary["actions_before_settled_quiescence"][names[i]] = (
            _r(sqe[settled, i].mean()) if settled.any() else None)
    for i in range(n + 1):
        summary["mean_executions"][names[i]] = _r(exe[:, i].mean())
    # The headline reads per-step values: in a binned run, those of the first MAX_CURVE_POINTS actions.
    per_step = summary if curves.bin == 1 else {**summary, **_curve_fields(
        dataclasses.replace(curves, **curves.prefix), names)}
    summary["headline"] = headline(experiment, per_step)
    summary["paper"] = dict(paper if paper is not None else PAPER.get(experiment, {}))
    # The claims read 100-action windows; a long (binned) run is not one of the paper's runs.
    summary["claims"] = claim_verdicts(experiment, names, results) if curves.bin == 1 else []
    return summary


def claim_verdicts(experiment: str, names: Sequence[str], results: list[dict[str, np.ndarray]]) -> list[dict]:
    """The claims registry's verdicts on this one run (its trials as the units,
    `claims_stats.measure`): id, paper, estimate, ci_low, ci_high, p_value (Holm over the
    experiment's claims), verdict. Empty for a scenario with no claims, fewer than 2 trials,
    or without the paper's behaviours (a custom scene under a paper experiment's name)."""
    claims = registry.claims_of(experiment)
    if not claims or len(results) < 2 or not all(
            n in names for n in _CLAIM_BEHAVIOURS.get(experiment, ())):
        return []
    rows = evaluate(claims, {experiment: [registry.Trials.from_results(names, results)]})
    return [{"id": r["id"], "paper": r["paper"], "unit": r["unit"], "estimate": _r(r["estimate"]),
             "ci_low": _r(r["ci_low"]), "ci_high": _r(r["ci_high"]),
             "p_value": None if r["p_value"] is None else _r(r["p_value"]), "verdict": r["verdict"]}
            for r in rows]


#: The behaviours the claims of each experiment read (`dexter_drake.claims`).
_CLAIM_BEHAVIOURS = {"table": (registry.ST, registry.RT), "three-objects": registry.BALLS,
                     "novel-surprise": (registry.RED, registry.BLUE)}
def _curve_fields(curves: StepCurves, names: Sequence[str]) -> dict[str, Any]:
    """summary.json's per-step curves (one point per `curves.bin` actions) as JSON lists."""
    n = len(names) - 1
    return {"mean_reward": [_r(x) for x in curves.mean_reward],
            "reward_std": [_r(x) for x in curves.reward_std],
            "mean_variance_change": {names[i]: [_r(x) for x in curves.mean_change[:, i]] for i in range(n)},
            "selection_rate": {names[i]: [_r(x) for x in curves.selection[:, i]] for i in range(n + 1)}}


def _window(rates: Sequence[float | None], first_action: int, last_action: int) -> float:
    """Mean over actions first..last (1-based, inclusive) of a per-step list."""
    vals = [v for v in rates[first_action - 1:last_action] if v is not None]
    return float(np.mean(vals)) if vals else float("nan")


def headline(experiment: str, summary: Mapping) -> dict:
    """Experiment-specific figures for the acceptance checks of issue 5."""
    out: dict[str, Any] = {"habituation_step": summary["habituation_step"]}
    names = summary["action_names"]
    change = summary["mean_variance_change"]
    if experiment == "table" and len(names) == 3:
        st, rt = names[0], names[1]
        out["reachtouch_overtakes_searchtrack_at_step"] = overtake_step(change[st], change[rt])
    abq = summary["actions_before_quiescence"]
    if experiment == "three-objects" or len(names) > 3:
        counts = {k: v for k, v in abq.items()}
        valid = [v for v in counts.values() if v is not None]
        if len(valid) == len(counts) and len(valid) >= 2:
            out["order_by_count"] = sorted(counts, key=lambda k: counts[k])
            out["max_over_min_count"] = _r(max(valid) / min(valid))
    if experiment == "novel-surprise" and len(names) == 3:
        red, blue = names[0], names[1]
        sel = summary["selection_rate"]
        rew = summary["mean_reward"]
        out["novelty_selection_26_35"] = {blue: _r(_window(sel[blue], 26, 35)),
                                          red: _r(_window(sel[red], 26, 35))}
        out["surprise_red_selection"] = {"41_50": _r(_window(sel[red], 41, 50)),
                                         "51_60": _r(_window(sel[red], 51, 60))}
        out["surprise_mean_reward"] = {"41_50": _r(_window(rew, 41, 50)),
                                       "51_60": _r(_window(rew, 51, 60))}
    return out
