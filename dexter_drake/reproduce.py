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

Everything is checked before anything is written (a bad scenario raises
ConfigError and leaves OUT untouched); every file is written atomically.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import multiprocessing
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from dexter_drake.affordance import MAGNITUDES, PRIORS, ModelConfig
from dexter_drake.atomic_io import write_bytes, write_json, write_npz
from dexter_drake.errors import ConfigError
from dexter_drake.exploration import NORMALISATIONS, SURPRISES, ExplorerConfig
from dexter_drake.intrinsic_reward import reward_names
from dexter_drake.sampled_world import Calibration, load_calibration, paper_calibration
from dexter_drake.scenario import Scenario, load_scenario, resolve_scenario, shipped_scenario_path

EXPERIMENTS = ("table", "three-objects", "novel-surprise")
MODES = ("sampled", "physics", "paper")
IMPLEMENTED_MODES = ("sampled", "physics", "paper")  # physics, paper: dexter_drake.physics_mode
HABITUATION_LEVEL = 0.05

#: The paper's reported figures (Hart 2009, Sec. IV-B), for comparison.
PAPER: dict[str, dict[str, Any]] = {
    "table": {"habituation_actions": [20, 30],
              "reachtouch_overtakes_searchtrack_after_actions": [5, 6],
              "source": "Fig. 3 and Sec. IV-B"},
    "three-objects": {"habituation_actions": [30, 40],
                      "actions_before_quiescence": {"REACHTOUCH(red)": 7, "REACHTOUCH(yellow)": 20,
                                                    "REACHTOUCH(blue)": 27},
                      "source": "Fig. 4 and Sec. IV-B"},
    "novel-surprise": {"blue_appears_after": 25, "red_displaced_after": 50,
                       "red_displacement_m": 0.25,
                       "reward_negligible_during_first_actions": [5, 10],
                       "blue_habituated_after_appearing_actions": 25,
                       "source": "Fig. 5 and Sec. IV-B"},
}


# -- configuration ---------------------------------------------------------------

def explorer_config(scenario: Scenario, file: str = "<scenario>") -> tuple[ExplorerConfig, ModelConfig]:
    """The program and model parameters of a scenario; ConfigError naming the field."""
    ex = scenario.exploration
    if ex.reward not in reward_names():
        raise ConfigError(file, "exploration.reward", f"unknown reward {ex.reward!r}; known: {', '.join(reward_names())}")
    if ex.normalisation not in NORMALISATIONS:
        raise ConfigError(file, "exploration.normalisation", f"must be one of {', '.join(NORMALISATIONS)}")
    if ex.prior not in PRIORS:
        raise ConfigError(file, "exploration.prior", f"must be one of {', '.join(PRIORS)}")
    if ex.magnitude not in MAGNITUDES:
        raise ConfigError(file, "exploration.magnitude", f"must be one of {', '.join(MAGNITUDES)}")
    if ex.surprise not in SURPRISES:
        raise ConfigError(file, "exploration.surprise", f"must be one of {', '.join(SURPRISES)}")
    if not 0.0 < ex.surprise_alpha < 1.0:
        raise ConfigError(file, "exploration.surprise_alpha", f"must be in (0, 1), got {ex.surprise_alpha}")
    if ex.filter_time_constant < 0.0:
        raise ConfigError(file, "exploration.filter_time_constant", f"must be >= 0, got {ex.filter_time_constant}")
    if ex.quiescence_on not in ("normalised", "raw"):
        raise ConfigError(file, "exploration.quiescence_on", "must be 'normalised' or 'raw'")
    if not 0.0 <= ex.q_initial <= 1.0:
        raise ConfigError(file, "exploration.q_initial", f"must be in [0, 1], got {ex.q_initial}")
    if ex.hold < 1:
        raise ConfigError(file, "exploration.hold", f"must be >= 1, got {ex.hold}")
    if not scenario.behaviours:
        raise ConfigError(file, "behaviours", "a model exploration program needs at least one behaviour")
    config = ExplorerConfig(actions=tuple(b.replace(" ", "") for b in scenario.behaviours),
                            epsilon=ex.epsilon, rho=ex.rho, epsilon_m=ex.epsilon_m,
                            learning_rate=ex.learning_rate, discount=ex.discount,
                            normalisation=ex.normalisation, hold=ex.hold, reward=ex.reward,
                            surprise=ex.surprise, surprise_alpha=ex.surprise_alpha,
                            filter_time_constant=ex.filter_time_constant,
                            quiescence_on=ex.quiescence_on, q_initial=ex.q_initial)
    return config, ModelConfig(prior=ex.prior, magnitude=ex.magnitude)


def apply_overrides(scenario: Scenario, overrides: Mapping[str, str], file: str = "--set") -> Scenario:
    """Returns a copy with `exploration` fields replaced from text (for ablations)."""
    ex = scenario.exploration
    values = {}
    for key, text in overrides.items():
        fields = {f.name: f for f in dataclasses.fields(ex)}
        if key not in fields:
            raise ConfigError(file, f"exploration.{key}", f"unknown field (known: {', '.join(fields)})")
        kind = type(getattr(ex, key))
        try:
            if kind is bool:
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                values[key] = text.lower() in ("true", "1")
            else:
                values[key] = kind(text)
        except ValueError:
            raise ConfigError(file, f"exploration.{key}", f"expected a {kind.__name__}, got {text!r}") from None
    return dataclasses.replace(scenario, exploration=dataclasses.replace(ex, **values))


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """Everything one trial needs (picklable, for the worker processes)."""

    scenario: Scenario
    calibration: Calibration
    config: ExplorerConfig
    model_config: ModelConfig
    seed: int
    actions: int


def _run_one(args: tuple[RunSpec, int]) -> dict[str, np.ndarray]:
    """Worker: one trial in the Drake Diagram; plain arrays back."""
    spec, trial = args
    from dexter_drake.diagrams.sampled_exploration import run_trial

    r = run_trial(spec.scenario, spec.calibration, spec.config, spec.model_config, spec.seed, trial,
                  spec.actions)
    return {"action": r.action, "success": r.success, "reward": r.reward, "change": r.change,
            "predicates": r.predicates, "first_quiescence_execution": r.first_quiescence_execution,
            "first_quiescence_step": r.first_quiescence_step,
            "settled_quiescence_execution": r.settled_quiescence_execution, "executions": r.executions}


class ProgressBar:
    """A minimal text progress bar on a stream (stderr), drawn by hand."""

    def __init__(self, total: int, label: str, stream=None, width: int = 30):
        self.total, self.label, self.width = max(total, 1), label, width
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self.start = time.perf_counter()
        self._draw()

    def _draw(self):
        frac = self.done / self.total
        fill = int(round(frac * self.width))
        elapsed = time.perf_counter() - self.start
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (self.width - fill)}] "
                          f"{self.done}/{self.total} {elapsed:5.1f}s")
        self.stream.flush()

    def update(self, n: int = 1):
        self.done += n
        self._draw()

    def close(self):
        self.stream.write("\n")
        self.stream.flush()


def _warm_up(_: int) -> int:
    """Imports the Diagram code in a fresh worker (so the first trial is not slower)."""
    import dexter_drake.diagrams.sampled_exploration  # noqa: F401

    return 0


@contextlib.contextmanager
def worker_pool(jobs: int) -> Iterator[Any]:
    """A spawn process pool of `jobs` warmed-up workers (None for jobs <= 1), to reuse across runs."""
    if jobs <= 1:
        yield None
        return
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(processes=jobs) as pool:
        pool.map(_warm_up, range(jobs))
        yield pool


def run_trials(spec: RunSpec, trials: int, jobs: int = 1, progress: Callable[[], None] | None = None,
               pool: Any = None) -> list[dict[str, np.ndarray]]:
    """Runs trials 0..trials-1, serially or in spawned processes; results in trial order.

    Args:
        pool: a `worker_pool` to use (else one is made when `jobs` > 1).
    """
    if pool is None and jobs > 1:
        with worker_pool(min(jobs, trials)) as own:
            return run_trials(spec, trials, jobs, progress, own)
    tasks = [(spec, t) for t in range(trials)]
    results = []
    if pool is None:
        for task in tasks:
            results.append(_run_one(task))
            if progress:
                progress()
        return results
    for r in pool.imap(_run_one, tasks, chunksize=1):
        results.append(r)
        if progress:
            progress()
    return results


# -- summary ----------------------------------------------------------------------

def _r(x: float) -> float | None:
    """Fixed float formatting: 6 decimals, NaN -> None (byte-stable JSON)."""
    x = float(x)
    return None if not math.isfinite(x) else round(x, 6)


def habituation_step(mean_reward: Sequence[float], level: float = HABITUATION_LEVEL) -> int | None:
    """The first step index k after which the mean reward stays below `level` (None: never)."""
    r = np.asarray(mean_reward, float)
    below = r < level
    for k in range(len(r)):
        if below[k:].all():
            return k
    return None


def overtake_step(a: Sequence[float], b: Sequence[float], start: int = 1) -> int | None:
    """First step >= start at which curve b rises above curve a after having been <= it."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    for k in range(max(start, 1), len(a)):
        if b[k] > a[k] and b[k - 1] <= a[k - 1]:
            return k
    return None


def summarise(experiment: str, mode: str, seed: int, actions: int, names: Sequence[str],
              results: list[dict[str, np.ndarray]], paper: Mapping | None = None) -> dict:
    """The summary.json dictionary of one run (fields of issue 5, plus headline checks)."""
    n = len(names) - 1
    act = np.stack([r["action"] for r in results])
    rew = np.stack([r["reward"] for r in results])
    chg = np.stack([r["change"] for r in results])
    fqe = np.stack([r["first_quiescence_execution"] for r in results])
    fqs = np.stack([r["first_quiescence_step"] for r in results])
    sqe = np.stack([r["settled_quiescence_execution"] for r in results])
    exe = np.stack([r["executions"] for r in results])
    mean_reward = rew.mean(axis=0)
    mean_change = chg.mean(axis=0)
    summary: dict[str, Any] = {
        "experiment": experiment, "mode": mode, "trials": len(results), "actions": int(actions),
        "seed": int(seed), "action_names": list(names),
        "mean_reward": [_r(x) for x in mean_reward],
        "reward_std": [_r(x) for x in rew.std(axis=0)],
        "mean_variance_change": {names[i]: [_r(x) for x in mean_change[:, i]] for i in range(n)},
        "selection_rate": {names[i]: [_r(x) for x in (act == i).mean(axis=0)] for i in range(n + 1)},
        "actions_before_quiescence": {}, "quiescence_step": {}, "quiesced_trials": {},
        "actions_before_settled_quiescence": {}, "mean_executions": {},
        "habituation_step": habituation_step(mean_reward),
    }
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
    summary["headline"] = headline(experiment, summary)
    summary["paper"] = dict(paper if paper is not None else PAPER.get(experiment, {}))
    return summary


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


# -- figures ------------------------------------------------------------------------

def _png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
    return buffer.getvalue()


def figures(summary: Mapping, rewards: np.ndarray) -> dict[str, bytes]:
    """PNG bytes of the Figs. 3-5-like plots, by file name."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = summary["action_names"][:-1]
    steps = np.arange(1, len(summary["mean_reward"]) + 1)
    out = {}
    mean = rewards.mean(axis=0)
    std = rewards.std(axis=0)
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.fill_between(steps, mean - std, mean + std, alpha=0.25, label="±1 std over trials")
    ax.plot(steps, mean, lw=1.5, label="mean reward")
    ax.axhline(HABITUATION_LEVEL, color="grey", ls=":", lw=1)
    ax.set(xlabel="action", ylabel="r_aff", title=f"{summary['experiment']}: reward per action "
           f"({summary['trials']} trials)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out["fig_reward.png"] = _png(fig)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.2))
    for name in names:
        ax.plot(steps, [np.nan if v is None else v for v in summary["mean_variance_change"][name]],
                lw=1.3, label=name)
    ax.set(xlabel="action", ylabel="normalised |ΔΣ|", title="change in model variance")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out["fig_variance_change.png"] = _png(fig)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    counts = [summary["actions_before_quiescence"][n] or 0.0 for n in names]
    ax.bar(range(len(names)), counts, color=[_bar_colour(n) for n in names])
    ax.set_xticks(range(len(names)), [n.replace("(", "\n(") for n in names], fontsize=8)
    ax.set(ylabel="executions", title="actions before quiescence")
    fig.tight_layout()
    out["fig_quiescence.png"] = _png(fig)
    plt.close(fig)
    return out


def _bar_colour(name: str) -> str:
    for c in ("red", "yellow", "green", "blue"):
        if f"({c})" in name:
            return {"yellow": "gold"}.get(c, c)
    return "grey"


# -- runs ---------------------------------------------------------------------------

def check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ConfigError("--mode", "mode", f"unknown mode {mode!r}; known: {', '.join(MODES)}")
    if mode not in IMPLEMENTED_MODES:
        raise ConfigError("--mode", "mode", f"mode {mode!r} is not implemented yet (only "
                          f"{', '.join(IMPLEMENTED_MODES)}; the close-the-loop issue adds it)")


@dataclasses.dataclass(frozen=True)
class Prepared:
    """A checked run, ready to execute: nothing has been written yet."""

    experiment: str
    spec: RunSpec
    names: tuple[str, ...]


def prepare(experiment: str, scenario: Scenario, file: str, seed: int, actions: int,
            calibration: Calibration | None = None, overrides: Mapping[str, str] | None = None) -> Prepared:
    """Checks a run's inputs (raises ConfigError) without writing anything."""
    if actions < 1:
        raise ConfigError("--actions", "actions", f"must be >= 1, got {actions}")
    if overrides:
        scenario = apply_overrides(scenario, overrides)
    config, model_config = explorer_config(scenario, file)
    cal = calibration or paper_calibration()
    from dexter_drake.sampled_world import SampledWorld

    SampledWorld(scenario, cal, config.actions)  # every behaviour has its object
    spec = RunSpec(scenario, cal, config, model_config, int(seed), int(actions))
    return Prepared(experiment, spec, config.action_names)


def execute(prepared: Prepared, mode: str, trials: int, jobs: int, out: Path | None,
            show_progress: bool = True, record: str | None = None, pool: Any = None,
            physics: list[dict] | None = None) -> dict:
    """Runs a prepared experiment; writes OUT/<experiment>/ if `out` is given.

    `physics` and `paper` modes run in `dexter_drake.physics_mode` (`record`:
    a Meshcat HTML replay of the first physics trial; `physics`: its physics
    trials when already run). `pool`: a sampled-mode `worker_pool` shared by
    several experiments.
    """
    if mode in ("physics", "paper"):
        from dexter_drake import physics_mode

        return physics_mode.execute(prepared, mode, trials, jobs, out, show_progress, record, physics)
    bar = ProgressBar(trials, f"{prepared.experiment:>15}") if show_progress else None
    results = run_trials(prepared.spec, trials, jobs, bar.update if bar else None, pool)
    if bar:
        bar.close()
    summary = summarise(prepared.experiment, mode, prepared.spec.seed, prepared.spec.actions,
                        prepared.names, results)
    if out is not None:
        folder = Path(out) / prepared.experiment
        stack = {k: np.stack([r[k] for r in results]) for k in results[0]}
        write_npz(folder / "trials.npz", action_names=np.array(prepared.names), **stack)
        for name, data in figures(summary, stack["reward"]).items():
            write_bytes(folder / name, data)
        write_json(folder / "summary.json", summary)
    return summary


def reproduce(experiments: Sequence[str], mode: str = "sampled", trials: int = 25, actions: int = 100,
              seed: int = 0, jobs: int = 1, out: Path | None = None, calibration: str | None = None,
              overrides: Mapping[str, str] | None = None, show_progress: bool = True,
              record: str | None = None) -> dict[str, dict]:
    """Runs shipped experiments (all checked before any runs or writes)."""
    check_mode(mode)
    if trials < 1:
        raise ConfigError("--trials", "trials", f"must be >= 1, got {trials}")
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
    from dexter_drake import physics_mode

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
    """Runs a user's scenario file; output folder named after the scenario."""
    check_mode(mode)
    if trials < 1:
        raise ConfigError("--trials", "trials", f"must be >= 1, got {trials}")
    scenario = load_scenario(scenario_file)
    cal = load_calibration(calibration) if calibration else None
    p = prepare(scenario.name, scenario, str(scenario_file), seed, actions, cal, overrides)
    return execute(p, mode, trials, jobs, out, show_progress, record)


# -- ablations (docs/interpretation.md) -------------------------------------------------

#: The alternatives to the chosen interpretation, as exploration overrides; the key
#: "@relocation_units" sets every object's relocation_units instead.
ABLATIONS: dict[str, dict[str, str]] = {
    "chosen": {},
    "variances read as m^2 (literal)": {"@relocation_units": "m2"},
    "no filter on Sigma-dot (single difference, literal)": {"filter_time_constant": "0"},
    "Q starts at 0 (no optimism)": {"q_initial": "0"},
    "no filter and Q starts at 0": {"filter_time_constant": "0", "q_initial": "0"},
    "Q starts at 0.1": {"q_initial": "0.1"},
    "Q starts at 0.3": {"q_initial": "0.3"},
    "hold: 2 quiet executions": {"hold": "2"},
    "no surprise check (literal)": {"surprise": "none"},
    "surprise: predicted change > epsilon_m": {"surprise": "change"},
    "prior as 1 pseudo-observation": {"prior": "pseudo"},
    "magnitude: geometric mean eigenvalue": {"magnitude": "geometric"},
    "magnitude: sum of std devs": {"magnitude": "std_sum"},
    "normaliser excludes the prior step": {"normalisation": "running_max_data"},
    "epsilon_m tests the raw change (model units)": {"quiescence_on": "raw"},
    "no normalisation": {"normalisation": "none"},
    "learning rate 0.2": {"learning_rate": "0.2"},
    "learning rate 1.0": {"learning_rate": "1.0"},
    "discount 0.9": {"discount": "0.9"},
}


def _with_units(scenario: Scenario, units: str) -> Scenario:
    objects = [dataclasses.replace(o, relocation_units=units) for o in scenario.objects]
    return dataclasses.replace(scenario, objects=objects)


def ablation_row(overrides: Mapping[str, str], seed: int = 0, trials: int = 25, actions: int = 100,
                 jobs: int = 1) -> dict:
    """Headline figures of the three experiments under one set of overrides."""
    ov = dict(overrides)
    units = ov.pop("@relocation_units", None)
    out = {}
    for name in EXPERIMENTS:
        scenario = resolve_scenario(name)
        if units:
            scenario = _with_units(scenario, units)
        p = prepare(name, scenario, str(shipped_scenario_path(name)), seed, actions, None, ov)
        out[name] = execute(p, "sampled", trials, jobs, None, show_progress=False)
    return out


def _never(x, text: str = "never") -> str:
    return text if x is None else str(x)


def ablation_markdown(rows: Mapping[str, Mapping[str, dict]]) -> str:
    """A markdown table of `ablation_row` results, one line per variant."""

    def f(x, digits=1):
        return "-" if x is None else f"{x:.{digits}f}"

    def counts(d, key):
        v = [d[key][f"REACHTOUCH({c})"] for c in ("red", "yellow", "blue")]
        ratio = f(v[2] / v[0]) if None not in v and v[0] else "-"
        return "/".join(f(x) for x in v), ratio

    lines = ["| variant | table hab. | RT overtakes ST | 3-obj hab. | 1st quiescence r/y/b (execs) | b/r "
             "| settled r/y/b | b/r | 1st quiescence r/y/b (step) | novelty blue/red 26-35 "
             "| surprise red 41-50 -> 51-60 | reward 41-50 -> 51-60 |",
             "|" + "---|" * 12]
    for label, r in rows.items():
        t, o, n = r["table"], r["three-objects"], r["novel-surprise"]
        first, fr = counts(o, "actions_before_quiescence")
        settled, sr = counts(o, "actions_before_settled_quiescence")
        steps, _ = counts(o, "quiescence_step")
        h = n["headline"]
        nov = h["novelty_selection_26_35"]
        lines.append(
            f"| {label} | {_never(t['habituation_step'])} "
            f"| {_never(t['headline'].get('reachtouch_overtakes_searchtrack_at_step'), '-')} "
            f"| {_never(o['habituation_step'])} | {first} | {fr} | {settled} | {sr} | {steps} "
            f"| {f(nov['REACHTOUCH(blue)'], 2)}/{f(nov['REACHTOUCH(red)'], 2)} "
            f"| {f(h['surprise_red_selection']['41_50'], 2)} -> {f(h['surprise_red_selection']['51_60'], 2)} "
            f"| {f(h['surprise_mean_reward']['41_50'], 3)} -> {f(h['surprise_mean_reward']['51_60'], 3)} |")
    return "\n".join(lines) + "\n"
