"""Reproduces the paper's three experiments (Sec. IV) and runs user scenarios.

A run is `trials` independent trials of `actions` actions, each a Drake
Simulator advancing the exploration Diagram (`diagrams/sampled_exploration.py`).
Trials run in the trial runner (`dexter_drake.app.runner`: a local spawn pool or
Dask; each worker builds its own Diagram) and are aggregated in trial order, so
every executor and number of workers gives byte-identical `summary.json`. Every
finished trial is kept in `OUT/trial_store/` first, so a rerun of a killed
command runs only the trials it lacks. Outputs go to `OUT/<experiment>/`:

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

import dataclasses
from pathlib import Path
from typing import Mapping, Sequence

from dexter_drake.app import physics_mode
from dexter_drake.app.figures import scenario_events
from dexter_drake.app.metrics import summarise
from dexter_drake.app.result_folder import check_output_folder, result_folder
from dexter_drake.app.run_config import (EXPERIMENTS, Prepared, check_mode, check_models_finite, check_run_size,
                                         prepare, robot_trial_cost)
from dexter_drake.app.run_files import write_trials_run
from dexter_drake.app.runner import Runner, RunnerOptions
from dexter_drake.app.trial_task import Task
from dexter_drake.atomic_io import json_bytes
from dexter_drake.errors import ConfigError
from dexter_drake.sampled_world import load_calibration
from dexter_drake.scenario import SHIPPED, resolve_scenario, shipped_scenario_path


def run_prepared(prepared: Sequence[Prepared], mode: str, trials: int, runner: Runner,
                 out: Path | None = None, record: str | None = None) -> dict[str, dict]:
    """Runs prepared experiments' trials with `runner`; writes OUT/<experiment>/ if `out` is given.

    All experiments' trials go to the runner at once (so `--jobs 2` keeps two workers
    busy across experiments; robot trials carry `robot_trial_cost`, so the costliest
    start first): in `physics` mode every trial on the robot; in `sampled` mode every
    trial in the sampled world; in `paper` mode first trial 0 of each experiment on the
    robot, then trials 1.. in the sampled world with the calibration fitted from it.
    `record`: a Meshcat HTML replay of each experiment's first robot trial.
    """
    check_mode(mode)
    robot: dict[str, list[dict]] = {p.experiment: [] for p in prepared}
    if mode in ("physics", "paper"):
        tasks, owners = [], []
        for p in prepared:
            replay = _record_path(record, p.experiment, len(prepared))
            mine = range(trials) if mode == "physics" else [0]
            cost = robot_trial_cost(p.experiment, p.spec.actions)
            tasks += [Task("physics", p.spec, t, replay if t == 0 else None, cost=cost) for t in mine]
            owners += [p.experiment] * len(mine)
        for owner, result in zip(owners, runner.run(tasks, _label(prepared, mode, "robot"))):
            robot[owner].append(result)
    fitted = {p.experiment: None for p in prepared}
    sampled: dict[str, list[dict]] = {p.experiment: [] for p in prepared}
    if mode in ("sampled", "paper"):
        tasks, owners = [], []
        for p in prepared:
            spec, first = p.spec, 0
            if mode == "paper":
                fitted[p.experiment] = physics_mode.fitted_calibration(spec, robot[p.experiment][0]["physics"])
                spec, first = dataclasses.replace(spec, calibration=fitted[p.experiment]), 1
            tasks += [Task("sampled", spec, t) for t in range(first, trials)]
            owners += [p.experiment] * (trials - first)
        for owner, result in zip(owners, runner.run(tasks, _label(prepared, mode, "sampled"))):
            sampled[owner].append(result)
    return {p.experiment: _finish(p, mode, robot[p.experiment], sampled[p.experiment], fitted[p.experiment], out)
            for p in prepared}


def _label(prepared: Sequence[Prepared], mode: str, world: str) -> str:
    """The progress display's label: the experiment (or how many), and the world in paper mode."""
    what = prepared[0].experiment if len(prepared) == 1 else f"{len(prepared)} experiments"
    return f"{what} ({mode}, {world})" if mode != "sampled" else what


def _finish(prepared: Prepared, mode: str, robot: list[dict], sampled: list[dict], fitted,
            out: Path | None) -> dict:
    """An experiment's summary from its trials' results (robot trials first); its files if `out`."""
    spec = prepared.spec
    arrays = [{k: v for k, v in r.items() if k != "physics"} for r in robot + sampled]
    check_models_finite(prepared, arrays)
    summary = summarise(prepared.experiment, mode, spec.seed, spec.actions, prepared.names, arrays)
    summary["variance_change"] = {"magnitude": spec.model_config.magnitude,
                                  "normalisation": spec.config.normalisation}  # what the figure's axis shows
    if robot:
        summary["physics"] = physics_mode.physics_summary([r["physics"] for r in robot], prepared.names)
    if fitted is not None:
        summary["fitted_calibration"] = dataclasses.asdict(fitted)
    if out is not None:  # trials.npz streamed, figures from what they need: nothing stacked whole
        files = {}
        if robot:
            files["physics_outcomes.json"] = json_bytes(
                [{k: v for k, v in r["physics"].items() if k != "records"} for r in robot])
        if fitted is not None:
            files["calibration_fitted.yaml"] = physics_mode.calibration_yaml(fitted).encode("utf-8")
        summary = write_trials_run(result_folder(out, prepared.experiment), prepared.names, arrays, summary,
                                   scenario_events(spec.scenario), files)
    return summary


def execute(prepared: Prepared, mode: str, trials: int, jobs: int = 1, out: Path | None = None,
            show_progress: bool = True, record: str | None = None, runner: Runner | None = None) -> dict:
    """Runs one prepared experiment (with `runner`, else a local one of `jobs` workers using
    OUT's trial store); writes OUT/<experiment>/ if `out` is given."""
    if runner is None:
        with Runner(RunnerOptions(jobs=jobs, quiet=not show_progress), out) as own:
            return run_prepared([prepared], mode, trials, own, out, record)[prepared.experiment]
    return run_prepared([prepared], mode, trials, runner, out, record)[prepared.experiment]


def reproduce(experiments: Sequence[str], mode: str = "sampled", trials: int = 25, actions: int = 100,
              seed: int = 0, jobs: int = 1, out: Path | None = None, calibration: str | None = None,
              overrides: Mapping[str, str] | None = None, show_progress: bool = True,
              record: str | None = None, options: RunnerOptions | None = None) -> dict[str, dict]:
    """Runs shipped experiments (all checked before any runs or writes).

    `options` (executor, jobs, scheduler, fresh, quiet) replaces `jobs` and `show_progress`.
    """
    options = _checked_options(mode, trials, actions, out, options, jobs, show_progress)
    cal = load_calibration(calibration) if calibration else None
    prepared = []
    for name in experiments:
        if name not in EXPERIMENTS:
            raise ConfigError("--experiment", "experiment", f"unknown {name!r}; known: {', '.join(EXPERIMENTS)}")
        prepared.append(prepare(name, resolve_scenario(name), str(shipped_scenario_path(name)), seed,
                                actions, cal, overrides))
    with Runner(options, out) as runner:
        return run_prepared(prepared, mode, trials, runner, out, record)


def _checked_options(mode: str, trials: int, actions: int, out: Path | None, options: RunnerOptions | None,
                     jobs: int, show_progress: bool) -> RunnerOptions:
    """A run's checks before any work (mode, size, runner options, output folder); the
    runner options (`options`, else a local pool of `jobs` workers)."""
    check_mode(mode)
    check_run_size(trials, actions)
    options = options or RunnerOptions(jobs=jobs, quiet=not show_progress)
    options.check()
    if out is not None:
        check_output_folder(out)
    return options


def _record_path(record: str | None, experiment: str, count: int) -> str | None:
    """--record FILE.html; with several experiments, FILE-<experiment>.html each."""
    if not record or count == 1:
        return record
    return str(Path(record).with_name(f"{Path(record).stem}-{experiment}{Path(record).suffix}"))


def explore(scenario_file: str, mode: str = "sampled", trials: int = 25, actions: int = 100, seed: int = 0,
            jobs: int = 1, out: Path | None = None, calibration: str | None = None,
            overrides: Mapping[str, str] | None = None, show_progress: bool = True,
            record: str | None = None, options: RunnerOptions | None = None) -> dict:
    """Runs a user's scenario file (or a shipped scenario by name); output folder named after
    the scenario."""
    options = _checked_options(mode, trials, actions, out, options, jobs, show_progress)
    scenario = resolve_scenario(scenario_file)  # a file, or a shipped name
    file = str(shipped_scenario_path(scenario_file)) if scenario_file in SHIPPED else str(scenario_file)
    cal = load_calibration(calibration) if calibration else None
    if out is not None:
        result_folder(out, scenario.name, file)
    p = prepare(scenario.name, scenario, file, seed, actions, cal, overrides)
    with Runner(options, out) as runner:
        return run_prepared([p], mode, trials, runner, out, record)[p.experiment]
