"""`dexter-drake claims`: every claim of the paper over many seeds, with intervals, tests, verdicts.

For each seed S of `--seeds`, each experiment runs `--trials` trials of
`--actions` actions with seed S (the paper's 25-trial run, replicated), and
every claim of `dexter_drake.claims` is judged over the seeds
(`dexter_drake.claims_stats`). Outputs, in `--out DIR` (written atomically):

* `claims.json`: the list of claim objects (id, paper, estimate, ci_low,
  ci_high, seeds_holding, seeds, p_value (Holm-corrected), verdict, ...);
* `run.json`: the command, mode, seeds, trials, actions and overrides;
* `mechanism.json` (sampled mode): per model, how its quiescence events came
  about (`mechanism`);
* `<mode>-seed<S>/<experiment>/summary.json` etc. for paper and physics
  modes (each seed's full `reproduce` folder).

Sampled mode runs the plain loop (`dexter_drake.exploration_loop`, equal to the
Diagram step for step, a test checks it) in `--jobs` processes; paper and
physics modes run `reproduce` per seed.
"""

from __future__ import annotations

import dataclasses
import re
import sys
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from dexter_drake.app import reproduce as reproduce_mod
from dexter_drake.app.run_config import EXPERIMENTS, Prepared, RunSpec, apply_overrides, check_mode, prepare
from dexter_drake.app.runner import Runner, RunnerOptions
from dexter_drake.app.trial_task import Task
from dexter_drake.atomic_io import write_json
from dexter_drake.claims import CLAIMS, Trials
from dexter_drake.claims_stats import evaluate
from dexter_drake.errors import ConfigError
from dexter_drake.exploration_loop import QUIESCENCE_FIELDS
from dexter_drake.scenario import resolve_scenario, shipped_scenario_path


def parse_seeds(text: str, option: str = "--seeds") -> list[int]:
    """ "0-19", "0,3,7" or "0-4,10" -> sorted distinct seeds; ConfigError otherwise."""
    seeds: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise ConfigError(option, "seeds", f"expected A-B or a comma-separated list, got {text!r}")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise ConfigError(option, "seeds", f"empty range {part!r}")
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


def sampled_results(spec: RunSpec, seeds: Sequence[int], trials: int, runner: Runner,
                    label: str = "trials") -> dict[int, list[dict[str, np.ndarray]]]:
    """Every seed's trials of one experiment in the plain loop, as the runner's tasks (so
    any executor, and the trial store, serve); {seed: [trial arrays]} in order."""
    tasks = [Task("plain", dataclasses.replace(spec, seed=int(s)), t) for s in seeds for t in range(trials)]
    flat = runner.run(tasks, label)
    return {s: flat[i * trials:(i + 1) * trials] for i, s in enumerate(seeds)}


def mechanism(names: Sequence[str], results: Mapping[int, Sequence[Mapping[str, np.ndarray]]],
              epsilon_m: float) -> dict[str, dict]:
    """Per model: its quiescence events, and how often the model quiesced on its own convergence.

    An event counts as "by the normaliser" when another model set the trial's
    running maximum and the change over the model's own largest change so far
    exceeds epsilon_m (`exploration_loop.QUIESCENCE_FIELDS`). First events are
    each trial's first quiescence of the model (what Fig. 4(c) counts).
    """
    col = {f: i for i, f in enumerate(QUIESCENCE_FIELDS)}
    out = {}
    for m, name in enumerate(names[:-1]):
        events, firsts = [], []
        for trials in results.values():
            for r in trials:
                e = r["quiescence_events"]
                e = e[e[:, col["model"]] == m] if len(e) else e
                events.extend(e.tolist())
                if len(e):
                    firsts.append(e[0].tolist())
        ev, fi = np.array(events).reshape(-1, len(col)), np.array(firsts).reshape(-1, len(col))

        def share(a, field="by_other"):
            return None if not len(a) else round(float(np.mean(a[:, col[field]])), 4)

        def mean(a, field):
            return None if not len(a) else round(float(np.mean(a[:, col[field]])), 4)

        out[name] = {"events": len(ev), "first_events": len(fi),
                     "share_by_normaliser": share(ev), "share_by_normaliser_first": share(fi),
                     "share_own_convergence_first": None if not len(fi) else round(1 - share(fi), 4),
                     "first_count_mean": mean(fi, "count"), "first_relative_change_mean": mean(fi, "relative"),
                     "first_own_change_mean": mean(fi, "own_change"),
                     "first_at_second_sample": (None if not len(fi) else
                                                round(float(np.mean(fi[:, col["count"]] == 2)), 4))}
    return out


def _runs_of(prepared: Prepared, results: Mapping[int, Sequence[Mapping]]) -> list[Trials]:
    return [Trials.from_results(prepared.names, results[s]) for s in sorted(results)]


def _load_trials(folder: Path, experiment: str) -> list[dict[str, np.ndarray]]:
    data = np.load(folder / experiment / "trials.npz")
    n = data["action"].shape[0]
    return [{k: data[k][i] for k in data.files if k != "action_names"} for i in range(n)]


def run_claims(experiments: Sequence[str], seeds: Sequence[int], mode: str = "sampled", trials: int = 25,
               actions: int = 100, jobs: int = 1, out: Path | None = None,
               overrides: Mapping[str, str] | None = None, show_progress: bool = True,
               command: str | None = None, options: RunnerOptions | None = None) -> dict:
    """Runs the experiments on every seed and judges every claim; writes `out` if given.

    `options` says where the trials run (default: a local pool of `jobs` workers); with
    `out`, finished trials are kept in its trial store, so a rerun resumes.

    Returns:
        {"claims": [claim objects], "run": {...}, "mechanism": {...}}.
    """
    check_mode(mode)
    for name, v in (("trials", trials), ("actions", actions), ("jobs", jobs)):
        if v < 1:
            raise ConfigError(f"--{name}", name, f"must be >= 1, got {v}")
    if not seeds:
        raise ConfigError("--seeds", "seeds", "no seed given")
    for name in experiments:
        if name not in EXPERIMENTS:
            raise ConfigError("--experiment", "experiment", f"unknown {name!r}; known: {', '.join(EXPERIMENTS)}")
    prepared = {name: prepare(name, resolve_scenario(name), str(shipped_scenario_path(name)), seeds[0], actions,
                              None, overrides) for name in experiments}
    runs: dict[str, list[Trials]] = {}
    mech: dict[str, dict] = {}
    if options is None:
        options = RunnerOptions(jobs=jobs, quiet=not show_progress)
    with Runner(options, out if mode == "sampled" else None) as runner:
        for name, p in prepared.items():
            if show_progress:
                print(f"claims: {name}, {len(seeds)} seeds x {trials} trials ({mode})", file=sys.stderr)
            if mode == "sampled":
                results = sampled_results(p.spec, seeds, trials, runner, f"{name:>15}")
                mech[name] = mechanism(p.names, results, p.spec.config.epsilon_m)
            else:
                results = {}
                for s in seeds:
                    ps = dataclasses.replace(p, spec=dataclasses.replace(p.spec, seed=int(s)))
                    with tempfile.TemporaryDirectory() as scratch:
                        folder = Path(out) / f"{mode}-seed{s}" if out is not None else Path(scratch)
                        with Runner(options, folder) as robot_runner:
                            reproduce_mod.execute(ps, mode, trials, jobs, folder, show_progress,
                                                  runner=robot_runner)
                        results[s] = _load_trials(folder, name)
            runs[name] = _runs_of(p, results)
    rows = evaluate(CLAIMS, runs)
    for row in rows:
        row["mode"] = mode
    run = {"command": command, "mode": mode, "seeds": list(map(int, seeds)), "trials": trials,
           "actions": actions, "experiments": list(experiments), "overrides": dict(overrides or {})}
    if out is not None:
        write_json(Path(out) / "claims.json", _finite(rows))
        write_json(Path(out) / "run.json", run)
        if mech:
            write_json(Path(out) / "mechanism.json", mech)
    return {"claims": rows, "run": run, "mechanism": mech}


def _finite(x):
    """NaN and inf become None (JSON null), floats rounded to 6 significant digits (byte-stable;
    a p-value of 3e-7 stays 3e-7, not 0)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(f"{float(x):.6g}") if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _cell(v, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    if isinstance(v, (list, tuple)):
        return "-".join(_cell(x, digits) for x in v)
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def table(rows: Sequence[Mapping], markdown: bool = False) -> str:
    """The claims as a text (or Markdown) table: id, paper, estimate [95 % CI], seeds, p, verdict."""
    head = ("claim", "paper", "estimate [95 % CI]", "seeds holding", "p (Holm)", "verdict")
    body = [(r["id"], _cell(r["paper"]),
             f"{_cell(r['estimate'])} [{_cell(r['ci_low'])}, {_cell(r['ci_high'])}]",
             f"{r['seeds_holding']}/{r['seeds']}",
             "-" if r["p_value"] is None else f"{r['p_value']:.2g}", r["verdict"]) for r in rows]
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(b) + " |" for b in body]
        return "\n".join(lines)
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(line, widths)).rstrip() for line in (head, *body))


# -- tuning and ablation ---------------------------------------------------------

#: The readings of the mechanism (issue 12, point 4): named `exploration:` overrides, in the
#: declared order of preference (earlier wins a tie). Each names its magnitude and normalisation,
#: so a row means the same whatever the shipped defaults. "shared_max" is the paper's sentence read
#: literally (the plain trace over one running maximum over all models); "sampling_noise" was
#: declared (appended last) before any result of it existed.
READINGS: dict[str, dict[str, str]] = {
    "shared_max": {"magnitude": "trace", "normalisation": "running_max"},
    "per_model_max": {"magnitude": "trace", "normalisation": "per_model"},
    "max_from_data": {"magnitude": "trace", "normalisation": "running_max_data"},
    "scale_free": {"magnitude": "log_trace", "normalisation": "none"},
    "sampling_noise": {"magnitude": "log_trace", "normalisation": "none", "quiescence_test": "sampling_noise"},
}

#: Stage 2 of the tuning: initial Q and the rate filter, with the stage-1 reading; in the
#: declared order of preference (the literal values first).
Q_AND_FILTER: tuple[dict[str, str], ...] = tuple(
    {"q_initial": q, "filter_time_constant": f} for f in ("0", "1") for q in ("0", "0.2"))


def tuning_score(rows: Sequence[Mapping]) -> tuple[int, int]:
    """The criterion declared in docs/interpretation.md before the choice: first the number of
    claims judged "reproduced", then the seeds holding summed over all claims (higher is better)."""
    return (sum(r["verdict"] == "reproduced" for r in rows), sum(int(r["seeds_holding"]) for r in rows))


def _effective(overrides: Mapping[str, str]) -> tuple:
    """The exploration block a set of overrides gives (so equal configurations run once)."""
    scenario = apply_overrides(resolve_scenario("table"), overrides)
    return tuple(sorted((k, tuple(sorted(v.items())) if isinstance(v, dict) else v)
                        for k, v in dataclasses.asdict(scenario.exploration).items()))


def ablation(candidates: Mapping[str, Mapping[str, str]], seeds: Sequence[int], trials: int = 25,
             actions: int = 100, jobs: int = 1, base: Mapping[str, str] | None = None,
             show_progress: bool = True, done: dict | None = None) -> dict:
    """Claims of every candidate (overrides on top of `base`) on `seeds`; the best by `tuning_score`,
    ties to the earlier candidate. `done`: results of configurations already run, by `_effective`."""
    rows = {}
    done = {} if done is None else done
    for name, over in candidates.items():
        merged = {**dict(base or {}), **dict(over)}
        key = (_effective(merged), tuple(seeds), trials, actions)
        if key not in done:
            if show_progress:
                print(f"ablation: {name} {merged}", file=sys.stderr)
            done[key] = run_claims(list(EXPERIMENTS), seeds, "sampled", trials, actions, jobs, None, merged,
                                   show_progress=False)
        result = done[key]
        rows[name] = {"overrides": merged, "score": list(tuning_score(result["claims"])),
                      "claims": result["claims"], "mechanism": result["mechanism"]}
    best = max(rows, key=lambda n: (tuple(rows[n]["score"]), -list(rows).index(n)))
    return {"seeds": list(map(int, seeds)), "trials": trials, "actions": actions, "best": best, "rows": rows}


def tune(seeds: Sequence[int], trials: int = 25, actions: int = 100, jobs: int = 1,
         show_progress: bool = True) -> dict:
    """The declared two-stage tuning: the reading first (at the shipped Q and filter), then initial
    Q and the filter with that reading. Returns both stages and the chosen overrides."""
    done: dict = {}
    stage1 = ablation(READINGS, seeds, trials, actions, jobs, show_progress=show_progress, done=done)
    reading = READINGS[stage1["best"]]
    named = {"q{q_initial}_tau{filter_time_constant}".format(**c): c for c in Q_AND_FILTER}
    stage2 = ablation(named, seeds, trials, actions, jobs, base=reading, show_progress=show_progress, done=done)
    return {"stage1_readings": stage1, "stage2_q_and_filter": stage2,
            "chosen": {**reading, **named[stage2["best"]]}, "chosen_reading": stage1["best"]}
