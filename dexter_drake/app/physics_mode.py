"""`--mode physics` and `--mode paper`: trials on the simulated robot.

* physics: every trial runs the exploration diagram on the simulated station
  (`diagrams.exploration.run_physics_trial`): schemas on the MultibodyPlant,
  features from perception of rendered camera images, MMI from contact.
* paper: the paper's protocol (Sec. IV: "a single trial was initially performed
  on the robot Dexter, and twenty-four additional trials ... using a realistic
  Dexter simulator [that] used the probabilistic models learned in the real
  trial"). Trial 0 runs on the simulated robot; the sampled world's success
  likelihoods and velocity and size noise are refitted from its outcomes (the
  position noise stays hand-set)
  (`sampled_world.fit_calibration`, starting from the run's calibration); the
  remaining trials run in the sampled world with that fitted calibration,
  which is saved beside the results as `calibration_fitted.yaml`.

Trials run in a spawn pool (each worker builds its own Diagram) and are
gathered in trial order, so `--jobs 2` gives the same results as `--jobs 1`.
Outputs (OUT/<experiment>/) are those of `dexter_drake.app.reproduce.execute`,
plus `physics_outcomes.json` (every physics action's outcome and cost) and, in
paper mode, `calibration_fitted.yaml`.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
from pathlib import Path
from typing import Callable

import numpy as np

from dexter_drake.app.figures import figures, scenario_events
from dexter_drake.app.metrics import summarise
from dexter_drake.app.result_folder import result_folder, write_run
from dexter_drake.app.run_config import check_models_finite
from dexter_drake.app.trial_pool import ProgressBar, sampled_trial
from dexter_drake.atomic_io import json_bytes, npz_bytes

def _array_fields() -> tuple[str, ...]:
    """The per-trial arrays (the fields of the sampled world's TrialResult but the models)."""
    from dexter_drake.diagrams.sampled_exploration import TrialResult

    return tuple(f.name for f in dataclasses.fields(TrialResult) if f.name != "models")


def _physics_one(args, on_action: Callable[[], None] | None = None) -> dict:
    """Worker: one physics trial; plain data back (picklable)."""
    spec, trial, record = args
    from dexter_drake.diagrams.exploration import run_physics_trial

    t = run_physics_trial(spec.scenario, spec.calibration, spec.config, spec.model_config, spec.seed, trial,
                          spec.actions, record=record,
                          on_action=(lambda k, rec: on_action()) if on_action else None)
    r = t.result
    out = {k: getattr(r, k) for k in _array_fields()}
    out["rejected_updates"] = np.array([m.rejected_updates for m in r.models], np.int64)
    out["physics"] = {
        "trial": int(trial), "wall_s": float(t.wall_s), "sim_s": float(t.sim_s),
        "policy_source": t.policy_source,
        "action_sim_s": [float(x) for x in t.action_sim_s],
        "outcomes": [{"request_id": int(o.request_id), "action": int(o.action), "success": bool(o.success),
                      "features": [float(x) for x in o.features], "defined": [bool(d) for d in o.defined],
                      "context": [[float(x) if np.isfinite(x) else None for x in row] for row in o.context]}
                     for o in t.outcomes],
        "records": [(rec.behaviour, bool(rec.success), tuple(float(x) for x in rec.features))
                    for rec in t.records],
    }
    return out


def run_physics_trials(spec, trials: list[int], jobs: int = 1, progress: Callable[[int], None] | None = None,
                       record: str | None = None) -> list[dict]:
    """Runs the given physics trials, in `jobs` spawned processes; results in trial order.

    `progress(n)` is called with n actions done (serial: after every action;
    in a pool: a whole trial at a time). `record` (an .html path) records the
    first trial in Meshcat.
    """
    return run_physics_tasks(_tasks(spec, trials, record), jobs, progress)


def _tasks(spec, trials: list[int], record: str | None) -> list[tuple]:
    """(spec, trial, record) tasks; only the first trial is recorded."""
    return [(spec, t, record if k == 0 else None) for k, t in enumerate(trials)]


def run_physics_tasks(tasks: list[tuple], jobs: int = 1,
                      progress: Callable[[int], None] | None = None) -> list[dict]:
    """Runs physics trials given as (spec, trial, record or None) tasks, possibly of
    several experiments, in `jobs` spawned processes; results in task order.

    Each trial depends only on its (spec, trial), so the pool changes nothing in
    the results, only when they arrive.
    """
    if jobs <= 1 or len(tasks) <= 1:
        results = []
        for task in tasks:
            results.append(_physics_one(task, (lambda: progress(1)) if progress else None))
        return results
    ctx = multiprocessing.get_context("spawn")
    results = []
    with ctx.Pool(processes=min(jobs, len(tasks))) as pool:
        for task, r in zip(tasks, pool.imap(_physics_one, tasks, chunksize=1)):
            results.append(r)
            if progress:
                progress(task[0].actions)
    return results


def physics_tasks(prepared, mode: str, trials: int, record: str | None = None) -> list[tuple]:
    """The physics trials an experiment runs in `mode`: all in physics mode, trial 0 in paper mode."""
    return _tasks(prepared.spec, list(range(trials)) if mode == "physics" else [0], record)


def sampled_trials(spec, trials: list[int], jobs: int = 1, progress: Callable[[int], None] | None = None) -> list[dict]:
    """Sampled-world trials with the given trial indices (the same draws as in
    `--mode sampled` for those indices), in trial order."""
    tasks = [(spec, t) for t in trials]
    results = []
    if jobs <= 1 or len(tasks) <= 1:
        for task in tasks:
            results.append(sampled_trial(task))
            if progress:
                progress(spec.actions)
        return results
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(processes=min(jobs, len(tasks))) as pool:
        for r in pool.imap(sampled_trial, tasks, chunksize=max(1, len(tasks) // (4 * jobs))):
            results.append(r)
            if progress:
                progress(spec.actions)
    return results


def fitted_calibration(spec, physics: dict):
    """The sampled world's calibration refitted from one physics trial's outcomes."""
    from dexter_drake.sampled_world import fit_calibration

    cal = fit_calibration(physics["records"], base=spec.calibration)
    return dataclasses.replace(cal, name=f"{spec.calibration.name}-fit-{spec.scenario.name}-trial{physics['trial']}")


def calibration_yaml(cal) -> str:
    """A calibration as YAML, loadable with `sampled_world.load_calibration`."""
    from pydrake.common.yaml import yaml_dump_typed

    return ("# Fitted from a physics trial (dexter_drake.app.physics_mode, --mode paper).\n"
            + yaml_dump_typed(cal))


def _physics_summary(physics: list[dict], names) -> dict:
    """Costs and success rates of the physics trials."""
    n = len(names) - 1
    wall = sum(p["wall_s"] for p in physics)
    sim = sum(p["sim_s"] for p in physics)
    actions = sum(len(p["outcomes"]) for p in physics)
    rates = {}
    for i in range(n):
        runs = [o for p in physics for o in p["outcomes"] if o["action"] == i]
        rates[names[i]] = {"executions": len(runs),
                           "mmi_success_rate": (round(float(np.mean([o["success"] for o in runs])), 6)
                                                if runs else None),
                           "features_defined_rate": (round(float(np.mean([bool(o["features"]) for o in runs])), 6)
                                                     if runs else None)}
    return {"trials": [p["trial"] for p in physics], "policy_source": sorted({p["policy_source"] for p in physics}),
            "wall_s": round(wall, 3), "sim_s": round(sim, 3),
            "wall_s_per_action": round(wall / max(actions, 1), 3),
            "real_time_factor": round(sim / wall, 4) if wall > 0 else None,
            "behaviours": rates}


def execute(prepared, mode: str, trials: int, jobs: int, out: Path | None, show_progress: bool = True,
            record: str | None = None, physics: list[dict] | None = None) -> dict:
    """Runs a prepared experiment in `physics` or `paper` mode; writes OUT/<experiment>/.

    Args:
        prepared: `dexter_drake.app.run_config.Prepared`.
        mode: "physics" or "paper".
        trials: trials in all (paper: 1 physics + trials - 1 sampled).
        jobs: worker processes.
        out: output folder (None: nothing written).
        show_progress: draw a progress bar on stderr.
        record: record the (first) physics trial in Meshcat to this .html file.
        physics: the physics trials' results when they were already run
            (`run_physics_tasks` on `physics_tasks`, e.g. several experiments'
            in one pool); None runs them here.
    """
    spec = prepared.spec
    if mode not in ("physics", "paper"):
        raise ValueError(f"physics_mode.execute: mode {mode!r} is not physics or paper")
    # The bar counts actions: a physics action takes seconds, a sampled trial milliseconds.
    bar = ProgressBar(trials * spec.actions, f"{prepared.experiment:>15} ({mode}, actions)") if show_progress else None
    tick = bar.update if bar else None
    extra: dict = {}
    if physics is None:
        physics = run_physics_tasks(physics_tasks(prepared, mode, trials, record), jobs, tick)
    elif tick:
        tick(len(physics) * spec.actions)
    if mode == "physics":
        results = physics
        fitted = None
    else:
        fitted = fitted_calibration(spec, physics[0]["physics"])
        sampled_spec = dataclasses.replace(spec, calibration=fitted)
        sampled = sampled_trials(sampled_spec, list(range(1, trials)), jobs, tick)
        results = physics + sampled
        extra["fitted_calibration"] = dataclasses.asdict(fitted)
    if bar:
        bar.close()
    arrays = [{k: r[k] for k in r if k != "physics"} for r in results]
    check_models_finite(prepared, arrays)
    summary = summarise(prepared.experiment, mode, spec.seed, spec.actions, prepared.names, arrays)
    summary["physics"] = _physics_summary([r["physics"] for r in physics], prepared.names)
    summary.update(extra)
    if out is not None:
        stack = {k: np.stack([r[k] for r in arrays]) for k in arrays[0]}
        files = {"trials.npz": npz_bytes(action_names=np.array(prepared.names), **stack),
                 **figures(summary, stack, scenario_events(prepared.spec.scenario)),
                 "physics_outcomes.json": json_bytes(
                     [{k: v for k, v in r["physics"].items() if k != "records"} for r in physics])}
        if fitted is not None:
            files["calibration_fitted.yaml"] = calibration_yaml(fitted).encode("utf-8")
        summary = write_run(result_folder(out, prepared.experiment), files, summary)
    return summary
