"""`dexter-drake compare`: intrinsic-reward families against r_aff, on the paper's experiments
and on the trap scenarios (docs/rewards.md).

For every (reward, experiment) it runs `trials` trials for each seed of `seeds` in the sampled
world's Drake Diagram (tasks of the trial runner, `app.runner`), then measures, on the pooled trials
(trials x seeds, independent streams):

* every experiment: `habituation_step` (the `summary.json` definition on the pooled mean reward
  curve; a program that never habituates scores `actions`, and `habituated` says whether it
  did), and per behaviour the share of actions (`share:<behaviour>`) and the executions
  before its model first quiesced (`quiescence_executions:<behaviour>`, trials that quiesced);
* the paper's experiments: the `summary.json` headline figures (the claims registry of issue
  12 is not on main yet): table `overtake_step`; three-objects `paper_order` (1 when the
  quiescence counts order red < yellow < blue) and the order itself; novel-surprise
  `novelty_selection_26_35` (blue) and `surprise_selection_51_60` (red);
* the trap scenarios (`scenario.TRAPS`): the share of actions on the trap object in actions
  1-50 and 51-100 and the mean reward on it in the last 20 actions.

Each metric has a 95 % percentile bootstrap interval over the pooled trials
(`scipy.stats.bootstrap`, 999 resamples, seeded) and, for every family but r_aff, a
two-sided permutation test of its difference from r_aff (`scipy.stats.permutation_test`, 999
permutations) with Holm's step-down correction within each family of tests (the families
against r_aff on one metric of one experiment).

Writes DIR/compare.json (one record per (reward, experiment, metric)), DIR/compare.md (the
table) and DIR/fig_<experiment>.png (the mean reward and, for a trap, the share of actions on
it, per family with 95 % bands); every file atomically, after every input is checked.
"""

from __future__ import annotations

import dataclasses
import io
import math
import time
import warnings
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from scipy import stats

from dexter_drake.app.metrics import HABITUATION_LEVEL
from dexter_drake.app.run_config import EXPERIMENTS, Prepared, prepare
from dexter_drake.app.runner import Runner, RunnerOptions
from dexter_drake.app.trial_task import Task
from dexter_drake.atomic_io import write_bytes, write_json, write_text
from dexter_drake.errors import ConfigError
from dexter_drake.intrinsic_reward import FAMILIES, reward_names
from dexter_drake.scenario import TRAPS, resolve_scenario, shipped_scenario_path

#: What `--experiment all` runs: the paper's three experiments, then the traps.
COMPARE_EXPERIMENTS = tuple(EXPERIMENTS) + tuple(TRAPS)
RESAMPLES = 999
BASELINE = "r_aff"


def parse_seeds(text: str) -> tuple[int, ...]:
    """"0-9" -> 0..9, "3" -> (3,), "1,4" -> (1, 4); ConfigError on anything else."""
    out: list[int] = []
    try:
        for part in str(text).split(","):
            lo, sep, hi = part.strip().partition("-")
            a, b = int(lo), int(hi) if sep else int(lo)
            if a < 0 or b < a:
                raise ValueError
            out += range(a, b + 1)
    except ValueError:
        raise ConfigError("--seeds", "seeds", f"expected A-B, A or A,B,... with 0 <= A <= B, got {text!r}") from None
    if len(set(out)) != len(out):
        raise ConfigError("--seeds", "seeds", f"repeated seed in {text!r}")
    return tuple(out)


def parse_rewards(text: str) -> tuple[str, ...]:
    """"all" or a comma-separated list of registered families; r_aff always first."""
    names = list(FAMILIES) if text == "all" else [t.strip() for t in str(text).split(",") if t.strip()]
    for name in names:
        if name not in reward_names():
            raise ConfigError("--rewards", "rewards", f"unknown reward {name!r}; known: {', '.join(reward_names())}")
    if len(set(names)) != len(names) or not names:
        raise ConfigError("--rewards", "rewards", f"need distinct reward names, got {text!r}")
    return tuple([BASELINE] + [n for n in names if n != BASELINE]) if BASELINE in names else tuple(names)


def parse_experiments(text: str) -> tuple[str, ...]:
    names = COMPARE_EXPERIMENTS if text == "all" else tuple(t.strip() for t in str(text).split(","))
    for name in names:
        if name not in COMPARE_EXPERIMENTS:
            raise ConfigError("--experiment", "experiment",
                              f"unknown {name!r}; known: {', '.join(COMPARE_EXPERIMENTS)}, all")
    return names


@dataclasses.dataclass(frozen=True)
class Trials:
    """The pooled per-trial arrays of one (reward, experiment): trials x seeds rows."""

    action: np.ndarray  # (T, A) action index per step
    reward: np.ndarray  # (T, A)
    executions: np.ndarray  # (T, n + 1)
    first_quiescence_execution: np.ndarray  # (T, n)
    change: np.ndarray  # (T, A, n) normalised |Sigma-dot| per model
    names: tuple[str, ...]


_ARRAYS = ("action", "reward", "executions", "first_quiescence_execution", "change")


def _stack(results: list[dict], names: Sequence[str]) -> Trials:
    return Trials(*(np.stack([r[k] for r in results]) for k in _ARRAYS), tuple(names))


def _ball(name: str) -> str:
    return name[name.index("(") + 1:-1] if "(" in name else name


@dataclasses.dataclass(frozen=True)
class Metric:
    """A statistic of a set of trials: g(mean over the trials of the per-trial rows x).

    Attributes:
        x: (trials, k) per-trial quantities.
        g: (B, k) means -> (B,) values, vectorised over B resamples (NaN: undefined).
    """

    x: np.ndarray
    g: Callable[[np.ndarray], np.ndarray]

    def value(self, rows: np.ndarray | None = None) -> float:
        x = self.x if rows is None else self.x[rows]
        return float(self.g(x.mean(axis=0)[None, :])[0])

    def of_resamples(self, rows: np.ndarray) -> np.ndarray | float:
        """The metric of each resample of trial indices: (n,) -> float, (B, n) -> (B,)."""
        m = self.x[rows.astype(int)].mean(axis=-2)
        return self.g(m[None, :])[0] if m.ndim == 1 else self.g(m)


def _first_stay_below(curves: np.ndarray, level: float, actions: int) -> np.ndarray:
    """`metrics.habituation_step` per row: first k after which every value is < level (never: actions)."""
    below = curves < level
    trailing = np.cumprod(below[:, ::-1], axis=1).sum(axis=1)
    return np.where(trailing > 0, curves.shape[1] - trailing, actions).astype(float)


def _first_overtake(a: np.ndarray, b: np.ndarray, actions: int) -> np.ndarray:
    """`metrics.overtake_step` per row: first k >= 1 with b > a at k and b <= a at k - 1 (never: actions)."""
    hit = (b[:, 1:] > a[:, 1:]) & (b[:, :-1] <= a[:, :-1])
    return np.where(hit.any(axis=1), hit.argmax(axis=1) + 1, actions).astype(float)


def _ratio(m: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(m[:, 1] > 0, m[:, 0] / np.where(m[:, 1] > 0, m[:, 1], 1.0), np.nan)


def metric_functions(experiment: str, t: Trials, actions: int, trap_action: int | None) -> dict[str, Metric]:
    """The metrics of one (reward, experiment)'s pooled trials, by name."""
    names = t.names
    n = len(names) - 1
    out: dict[str, Metric] = {}
    out["habituation_step"] = Metric(t.reward, lambda m: _first_stay_below(m, HABITUATION_LEVEL, actions))
    for i in range(n):
        out[f"share:{names[i]}"] = Metric(t.executions[:, i:i + 1] / actions, lambda m: m[:, 0])
        q = t.first_quiescence_execution[:, i]
        out[f"quiescence_executions:{names[i]}"] = Metric(
            np.column_stack([np.where(q >= 0, q, 0), q >= 0]).astype(float), _ratio)
    if experiment == "table" and n == 2:
        # summary.json's: REACHTOUCH's mean variance change rises above SEARCHTRACK's.
        out["overtake_step"] = Metric(np.concatenate([t.change[:, :, 0], t.change[:, :, 1]], axis=1),
                                      lambda m: _first_overtake(m[:, :actions], m[:, actions:], actions))
    colours = [_ball(x) for x in names[:n]]
    if experiment == "three-objects" and all(c in colours for c in ("red", "yellow", "blue")):
        idx = [colours.index(c) for c in ("red", "yellow", "blue")]
        parts = [out[f"quiescence_executions:{names[i]}"].x for i in idx]

        def order(m: np.ndarray) -> np.ndarray:
            r, y, b = (_ratio(m[:, 2 * k:2 * k + 2]) for k in range(3))
            return ((r < y) & (y < b)).astype(float)

        out["paper_order"] = Metric(np.concatenate(parts, axis=1), order)
    if experiment == "novel-surprise" and n == 2:
        out["novelty_selection_26_35"] = Metric((t.action[:, 25:35] == 1).mean(axis=1)[:, None],
                                                lambda m: m[:, 0])
        out["surprise_selection_51_60"] = Metric((t.action[:, 50:60] == 0).mean(axis=1)[:, None],
                                                 lambda m: m[:, 0])
    if trap_action is not None:
        half = actions // 2
        out["trap_share_1_50"] = Metric((t.action[:, :half] == trap_action).mean(axis=1)[:, None],
                                        lambda m: m[:, 0])
        out["trap_share_51_100"] = Metric((t.action[:, half:] == trap_action).mean(axis=1)[:, None],
                                          lambda m: m[:, 0])
        on = t.action[:, -20:] == trap_action
        out["trap_reward_last20"] = Metric(
            np.column_stack([(t.reward[:, -20:] * on).sum(axis=1), on.sum(axis=1)]).astype(float), _ratio)
    return out


def interval(metric: Metric, seed: int = 0) -> tuple[float, float]:
    """95 % percentile bootstrap interval over the trials (`scipy.stats.bootstrap`; NaN if degenerate)."""
    rows = np.arange(metric.x.shape[0])
    if len(rows) < 2 or not math.isfinite(metric.value()):
        return math.nan, math.nan

    def statistic(r, axis=-1):
        return metric.of_resamples(r)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a degenerate resample distribution gives a point interval
        res = stats.bootstrap((rows,), statistic, vectorized=True, n_resamples=RESAMPLES, batch=100,
                              method="percentile", confidence_level=0.95,
                              random_state=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def permutation_p(a: Metric, b: Metric, seed: int = 0) -> float:
    """Two-sided permutation p-value of the metric's difference between two sets of trials."""
    x = np.concatenate([a.x, b.x])
    na, nb = a.x.shape[0], b.x.shape[0]
    if not math.isfinite(a.value() - b.value()):
        return math.nan

    pooled = Metric(x, a.g)

    def statistic(i, j, axis=-1):
        return pooled.of_resamples(i) - pooled.of_resamples(j)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = stats.permutation_test((np.arange(na), np.arange(na, na + nb)), statistic,
                                     permutation_type="independent", vectorized=True, n_resamples=RESAMPLES,
                                     batch=100, alternative="two-sided",
                                     random_state=np.random.default_rng(seed))
    return float(res.pvalue) if math.isfinite(res.pvalue) else math.nan


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (Holm 1979); NaN stays NaN and is not counted."""
    idx = [i for i, p in enumerate(pvalues) if math.isfinite(p)]
    order = sorted(idx, key=lambda i: pvalues[i])
    m = len(order)
    out = [math.nan] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        out[i] = running
    return out


def _r(x: float) -> float | None:
    return None if not math.isfinite(x) else round(float(x), 6)


@dataclasses.dataclass(frozen=True)
class ComparePlan:
    """A checked comparison: nothing has run or been written yet."""

    rewards: tuple[str, ...]
    experiments: tuple[str, ...]
    seeds: tuple[int, ...]
    trials: int
    actions: int
    prepared: dict[tuple[str, str, int], Prepared]


def plan(rewards: str, experiments: str, seeds: str, trials: int, actions: int) -> ComparePlan:
    """Checks every input (ConfigError naming the option) before anything runs."""
    if trials < 2:
        raise ConfigError("--trials", "trials", f"must be >= 2 (for intervals), got {trials}")
    if actions < 60:
        raise ConfigError("--actions", "actions", f"must be >= 60 (the metrics read actions 51-60), got {actions}")
    r, e, s = parse_rewards(rewards), parse_experiments(experiments), parse_seeds(seeds)
    prepared = {}
    for exp in e:
        scenario = resolve_scenario(exp)
        for name in r:
            for seed in s:
                prepared[(name, exp, seed)] = prepare(exp, scenario, str(shipped_scenario_path(exp)), seed,
                                                      actions, overrides={"reward": name})
    return ComparePlan(r, e, s, trials, actions, prepared)


def _trap_action(experiment: str, names: Sequence[str]) -> int | None:
    trap = TRAPS.get(experiment)
    if trap is None:
        return None
    scenario = resolve_scenario(experiment)
    colour = next(o.colour for o in scenario.objects if o.name == trap)
    return next(i for i, b in enumerate(names[:-1]) if _ball(b) == colour)


def compare(p: ComparePlan, jobs: int = 1, out: Path | None = None, show_progress: bool = True,
            command: str = "", options: RunnerOptions | None = None) -> dict:
    """Runs a plan and measures it; writes OUT/compare.json, compare.md and figures if given.

    The trials go to the trial runner (`options`: executor, jobs, scheduler, fresh,
    quiet; default a local one of `jobs` workers), with OUT's trial store.
    """
    start = time.perf_counter()
    options = options or RunnerOptions(jobs=jobs, quiet=not show_progress)
    tasks, owners = [], []
    for exp in p.experiments:
        for name in p.rewards:
            for seed in p.seeds:
                prep = p.prepared[(name, exp, seed)]
                tasks += [Task("sampled", prep.spec, t) for t in range(p.trials)]
                owners += [(name, exp)] * p.trials
    with Runner(options, out) as runner:
        results = runner.run(tasks, "compare")
    pooled: dict[tuple[str, str], Trials] = {}
    for exp in p.experiments:
        for name in p.rewards:
            mine = [r for r, owner in zip(results, owners) if owner == (name, exp)]
            pooled[(name, exp)] = _stack(mine, p.prepared[(name, exp, p.seeds[0])].names)
    run_seconds = time.perf_counter() - start
    records = []
    for exp in p.experiments:
        names = pooled[(p.rewards[0], exp)].names
        trap = _trap_action(exp, names)
        base = (metric_functions(exp, pooled[(BASELINE, exp)], p.actions, trap)
                if BASELINE in p.rewards else {})
        for name in p.rewards:
            fns = metric_functions(exp, pooled[(name, exp)], p.actions, trap)
            for metric, f in fns.items():
                lo, hi = interval(f)
                rec = {"reward": name, "experiment": exp, "metric": metric, "estimate": _r(f.value()),
                       "ci_low": _r(lo), "ci_high": _r(hi), "seeds": list(p.seeds), "trials": p.trials,
                       "p_vs_r_aff": None, "p_holm": None}
                if metric == "habituation_step":
                    rec["habituated"] = rec["estimate"] is not None and rec["estimate"] < p.actions
                if name != BASELINE and base:
                    rec["p_vs_r_aff"] = _r(permutation_p(f, base[metric]))
                records.append(rec)
            if exp == "three-objects":
                q = {b: fns[f"quiescence_executions:{b}"].value() for b in names[:-1]}
                ordered = sorted((b for b in q if math.isfinite(q[b])), key=lambda b: q[b])
                records.append({"reward": name, "experiment": exp, "metric": "order_by_quiescence",
                                "estimate": None, "ci_low": None, "ci_high": None, "seeds": list(p.seeds),
                                "trials": p.trials, "p_vs_r_aff": None, "p_holm": None,
                                "text": " < ".join(_ball(b) for b in ordered)})
    # Holm's family: the pairwise tests against r_aff of one metric in one experiment.
    families: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        if r["p_vs_r_aff"] is not None:
            families.setdefault((r["experiment"], r["metric"]), []).append(r)
    for family in families.values():
        for r, q in zip(family, holm([r["p_vs_r_aff"] for r in family])):
            r["p_holm"] = _r(q)
    result = {"format": "dexter-drake compare", "version": 1, "command": command, "mode": "sampled",
              "rewards": list(p.rewards), "experiments": list(p.experiments), "seeds": list(p.seeds),
              "trials": p.trials, "actions": p.actions,
              "metrics_source": "summary.json definitions (claims registry not on main)",
              "run_seconds": round(run_seconds, 1), "records": records}
    if out is not None:
        out = Path(out)
        for exp in p.experiments:
            write_bytes(out / f"fig_{exp}.png", _figure(exp, p, pooled))
        write_text(out / "compare.md", table(result))
        write_json(out / "compare.json", result)
    return result


def _fmt(rec: dict) -> str:
    if rec.get("text") is not None:
        return rec["text"]
    if rec["estimate"] is None:
        return "-"
    ci = "" if rec["ci_low"] is None else f" [{rec['ci_low']:.3g}, {rec['ci_high']:.3g}]"
    star = "" if rec["p_holm"] is None else (" *" if rec["p_holm"] < 0.05 else "")
    return f"{rec['estimate']:.3g}{ci}{star}"


def table(result: dict) -> str:
    """A Markdown table per experiment: metrics x rewards, estimate [95 % CI], * = Holm p < 0.05 vs r_aff."""
    lines = [f"# compare: {', '.join(result['rewards'])}", "",
             f"`{result['command']}`; seeds {result['seeds'][0]}-{result['seeds'][-1]}, "
             f"{result['trials']} trials x {result['actions']} actions per seed, sampled world. "
             "Estimate [95 % bootstrap interval]; * : differs from r_aff (permutation test, Holm-adjusted "
             "over the families on that metric, p < 0.05). habituation_step = actions means never.", ""]
    for exp in result["experiments"]:
        recs = [r for r in result["records"] if r["experiment"] == exp]
        metrics = list(dict.fromkeys(r["metric"] for r in recs))
        lines += [f"## {exp}", "", "| metric | " + " | ".join(result["rewards"]) + " |",
                  "|---|" + "---|" * len(result["rewards"])]
        for m in metrics:
            cells = []
            for name in result["rewards"]:
                rec = next((r for r in recs if r["metric"] == m and r["reward"] == name), None)
                cells.append("-" if rec is None else _fmt(rec))
            lines.append(f"| {m} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _figure(exp: str, p: ComparePlan, pooled: dict) -> bytes:
    """Mean reward per action per family with a 95 % band (and the trap share for a trap)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = pooled[(p.rewards[0], exp)].names
    trap = _trap_action(exp, names)
    panels = 2 if trap is not None else 1
    fig, axes = plt.subplots(1, panels, figsize=(6 * panels, 3.4), squeeze=False)
    steps = np.arange(1, p.actions + 1)
    for name in p.rewards:
        t = pooled[(name, exp)]
        curves = [(axes[0, 0], t.reward)]
        if trap is not None:
            curves.append((axes[0, 1], (t.action == trap).astype(float)))
        for ax, data in curves:
            mean = data.mean(axis=0)
            half = 1.96 * data.std(axis=0, ddof=1) / math.sqrt(data.shape[0])
            ax.plot(steps, mean, lw=1.2, label=name)
            ax.fill_between(steps, mean - half, mean + half, alpha=0.2)
    axes[0, 0].set(xlabel="action", ylabel="mean reward (own units)", title=f"{exp}: reward")
    if trap is not None:
        axes[0, 1].set(xlabel="action", ylabel="share of trials on the trap",
                       title=f"{exp}: {names[trap]}")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()
