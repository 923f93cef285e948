"""Reproduces the paper's three experiments (Sec. IV) and runs user scenarios.

A run is `trials` independent trials of `actions` actions, each a Drake
Simulator advancing the exploration Diagram (`diagrams/sampled_exploration.py`).
Trials run in a process pool (spawn; each worker builds its own Diagram) and
are aggregated in trial order, so `--jobs 1` and `--jobs 2` give byte-identical
`summary.json`. Outputs go to `OUT/<experiment>/`:

* `summary.json`: the headline figures (fields listed in `summarise`) beside
  the paper's;
* `trials.npz`: per-trial, per-step arrays (action, success, reward, change,
  predicates) and per-trial quiescence counts;
* `fig_reward.png`, `fig_variance_change.png`, `fig_quiescence.png`: like the
  paper's Figs. 3-5 (a), (b) and 4(c).

Everything is checked before anything runs or is written (a bad scenario or an
unusable OUT raises ConfigError and leaves OUT untouched); each OUT/<experiment>/
is written whole (`dexter_drake.app.result_folder`: a temporary sibling renamed
into place, with the sha256 of every file in `summary.json`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from dexter_drake.app import physics_mode
from dexter_drake.app.figures import scenario_events
from dexter_drake.app.metrics import summarise
from dexter_drake.app.result_folder import check_output_folder, result_folder
from dexter_drake.app.run_config import (EXPERIMENTS, Prepared, check_mode, check_models_finite, check_run_size,
                                         prepare)
from dexter_drake.app.run_files import steps_scratch, write_trials_run
from dexter_drake.app.trial_pool import ProgressBar, run_trials, worker_pool
from dexter_drake.errors import ConfigError
from dexter_drake.sampled_world import load_calibration
from dexter_drake.scenario import SHIPPED, resolve_scenario, shipped_scenario_path


def execute(prepared: Prepared, mode: str, trials: int, jobs: int, out: Path | None,
            show_progress: bool = True, record: str | None = None, pool: Any = None,
            physics: list[dict] | None = None) -> dict:
    """Runs a prepared experiment; writes OUT/<experiment>/ if `out` is given.

    `physics` and `paper` modes run in `dexter_drake.app.physics_mode` (`record`:
    a Meshcat HTML replay of the first physics trial; `physics`: its physics
    trials when already run). `pool`: a sampled-mode `worker_pool` shared by
    several experiments.
    """
    if mode in ("physics", "paper"):
        return physics_mode.execute(prepared, mode, trials, jobs, out, show_progress, record, physics)
    bar = ProgressBar(trials, f"{prepared.experiment:>15}") if show_progress else None
    folder = None if out is None else result_folder(out, prepared.experiment)
    with steps_scratch(folder) as steps:  # long trials stream their steps here; gone at the end
        results = run_trials(prepared.spec, trials, jobs, bar.update if bar else None, pool, steps)
        if bar:
            bar.close()
        check_models_finite(prepared, results)
        summary = summarise(prepared.experiment, mode, prepared.spec.seed, prepared.spec.actions,
                            prepared.names, results)
        if folder is not None:  # trials.npz streamed; nothing of the run's length is stacked in memory
            summary = write_trials_run(folder, prepared.names, results, summary,
                                       scenario_events(prepared.spec.scenario))
    return summary


def reproduce(experiments: Sequence[str], mode: str = "sampled", trials: int = 25, actions: int = 100,
              seed: int = 0, jobs: int = 1, out: Path | None = None, calibration: str | None = None,
              overrides: Mapping[str, str] | None = None, show_progress: bool = True,
              record: str | None = None) -> dict[str, dict]:
    """Runs shipped experiments (all checked before any runs or writes)."""
    check_mode(mode)
    check_run_size(trials, actions)
    if out is not None:
        check_output_folder(out)
    cal = load_calibration(calibration) if calibration else None
    prepared = []
    for name in experiments:
        if name not in EXPERIMENTS:
            raise ConfigError("--experiment", "experiment", f"unknown {name!r}; known: {', '.join(EXPERIMENTS)}")
        prepared.append(prepare(name, resolve_scenario(name), str(shipped_scenario_path(name)), seed,
                                actions, cal, overrides))
    physics = {p.experiment: None for p in prepared}
    if mode in ("physics", "paper") and jobs > 1 and len(prepared) > 1:
        physics = _physics_of_all(prepared, mode, trials, jobs, show_progress, record)
    with worker_pool(jobs if mode == "sampled" else 1) as pool:
        return {p.experiment: execute(p, mode, trials, jobs, out, show_progress,
                                      _record_path(record, p.experiment, len(prepared)), pool,
                                      physics[p.experiment])
                for p in prepared}


def _physics_of_all(prepared: Sequence[Prepared], mode: str, trials: int, jobs: int, show_progress: bool,
                    record: str | None) -> dict[str, list[dict]]:
    """Every experiment's physics trials in one pool (in paper mode one trial each, so
    `--jobs 2` runs two experiments' robot trials at once); by experiment, in trial order."""
    tasks, owners = [], []
    for p in prepared:
        mine = physics_mode.physics_tasks(p, mode, trials, _record_path(record, p.experiment, len(prepared)))
        tasks += mine
        owners += [p.experiment] * len(mine)
    total = sum(task[0].actions for task in tasks)
    bar = ProgressBar(total, f"{'robot trials':>15} ({mode}, actions)") if show_progress else None
    results = physics_mode.run_physics_tasks(tasks, jobs, bar.update if bar else None)
    if bar:
        bar.close()
    out: dict[str, list[dict]] = {p.experiment: [] for p in prepared}
    for owner, r in zip(owners, results):
        out[owner].append(r)
    return out


def _record_path(record: str | None, experiment: str, count: int) -> str | None:
    """--record FILE.html; with several experiments, FILE-<experiment>.html each."""
    if not record or count == 1:
        return record
    return str(Path(record).with_name(f"{Path(record).stem}-{experiment}{Path(record).suffix}"))


def explore(scenario_file: str, mode: str = "sampled", trials: int = 25, actions: int = 100, seed: int = 0,
            jobs: int = 1, out: Path | None = None, calibration: str | None = None,
            overrides: Mapping[str, str] | None = None, show_progress: bool = True,
            record: str | None = None) -> dict:
    """Runs a user's scenario file (or a shipped scenario by name); output folder named after
    the scenario."""
    check_mode(mode)
    check_run_size(trials, actions)
    if out is not None:
        check_output_folder(out)
    scenario = resolve_scenario(scenario_file)  # a file, or a shipped name
    file = str(shipped_scenario_path(scenario_file)) if scenario_file in SHIPPED else str(scenario_file)
    cal = load_calibration(calibration) if calibration else None
    if out is not None:
        result_folder(out, scenario.name, file)
    p = prepare(scenario.name, scenario, file, seed, actions, cal, overrides)
    return execute(p, mode, trials, jobs, out, show_progress, record)
