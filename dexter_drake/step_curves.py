"""A run's per-step curves (summary.json), computed in chunks of steps, binned for long runs.

The curves are the mean reward over trials per action, its spread (std over
trials), the mean normalised variance change per model and the selection rate
per action. A run of at most `MAX_CURVE_POINTS` actions keeps one point per
action, exactly as the whole arrays would give them; a longer run keeps at most
`MAX_CURVE_POINTS` points, each the mean of the per-step values of `bin`
consecutive actions (the last bin may be shorter), so the summary, and the
memory to make it, stay bounded whatever the number of actions. The per-step
data itself stays whole in `trials.npz`.

The trials' arrays are read `chunk_steps` actions at a time (any sequence
supporting slices: numpy arrays or memory maps), so no whole-run array is built;
numpy's reductions over the trial axis give the same bits for a slice as for the
whole, so a chunked unbinned curve equals the whole-array one bit for bit.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import numpy as np

#: Most points a summary curve holds; runs of at most this many actions keep one per action.
MAX_CURVE_POINTS = 10_000
#: Trial-steps (cells) read at once when computing curves: bounds the working memory.
CHUNK_CELLS = 1 << 16


def curve_bin(actions: int) -> int:
    """Actions per curve point: 1 up to MAX_CURVE_POINTS actions, else ceil(actions / MAX_CURVE_POINTS)."""
    return 1 if actions <= MAX_CURVE_POINTS else -(-actions // MAX_CURVE_POINTS)


def chunk_steps(trials: int, bin_width: int) -> int:
    """Actions per chunk: a whole number of bins, about CHUNK_CELLS trial-steps."""
    return bin_width * max(1, CHUNK_CELLS // max(1, trials * bin_width))


def bin_steps(actions: int, bin_width: int) -> np.ndarray:
    """The mean (1-based) action number of each curve point: 1..actions when unbinned."""
    starts = np.arange(0, actions, bin_width)
    ends = np.minimum(starts + bin_width, actions)
    return (starts + 1 + ends) / 2.0


@dataclasses.dataclass
class StepCurves:
    """The per-step curves of a run, binned by `bin` actions per point.

    Attributes:
        bin: actions per point (1: one point per action).
        mean_reward, reward_std: (points,) mean and std over trials of r_aff.
        mean_change: (points, n) mean normalised |dSigma| per model.
        selection: (points, n + 1) fraction of trials selecting each action (NOOP last).
        habituation_step: first step index after which the per-step mean reward stays
            below the level (None: never), exact whatever the bin.
        prefix: the same four curves unbinned over the first min(actions,
            MAX_CURVE_POINTS) actions (for per-step readings of early windows).
    """

    bin: int
    mean_reward: np.ndarray
    reward_std: np.ndarray
    mean_change: np.ndarray
    selection: np.ndarray
    habituation_step: int | None
    prefix: dict[str, np.ndarray]


def _bin_means(values: np.ndarray, bin_width: int) -> np.ndarray:
    """Means of consecutive blocks of `bin_width` rows (the last may be shorter)."""
    if bin_width == 1:
        return values
    starts = np.arange(0, values.shape[0], bin_width)
    counts = np.minimum(starts + bin_width, values.shape[0]) - starts
    sums = np.add.reduceat(values, starts, axis=0)
    return sums / counts.reshape((-1,) + (1,) * (values.ndim - 1))


def step_curves(results: Sequence[Mapping[str, np.ndarray]], n: int, level: float) -> StepCurves:
    """The curves of trials' "reward" (actions,), "change" (actions, n) and "action" (actions,)
    arrays (numpy arrays or `step_columns.ColumnFile`s), read in chunks; `level`: the
    habituation level (r_aff units)."""
    trials, actions = len(results), len(results[0]["reward"])
    width = curve_bin(actions)
    step = chunk_steps(trials, width)
    keep = min(actions, MAX_CURVE_POINTS)
    parts: dict[str, list[np.ndarray]] = {"mean_reward": [], "reward_std": [], "mean_change": [], "selection": []}
    prefix: dict[str, list[np.ndarray]] = {k: [] for k in parts}
    last_not_below = -1
    for start in range(0, actions, step):
        stop = min(start + step, actions)
        reward = np.stack([r["reward"][start:stop] for r in results])
        change = np.stack([r["change"][start:stop] for r in results])
        action = np.stack([r["action"][start:stop] for r in results])
        mean_reward = reward.mean(axis=0)
        chunk = {"mean_reward": mean_reward, "reward_std": reward.std(axis=0),
                 "mean_change": change.mean(axis=0),
                 "selection": np.stack([(action == i).mean(axis=0) for i in range(n + 1)], axis=1)}
        not_below = np.flatnonzero(~(mean_reward < level))
        if not_below.size:
            last_not_below = start + int(not_below[-1])
        for key, values in chunk.items():
            parts[key].append(_bin_means(values, width))
            if start < keep:
                prefix[key].append(values[:keep - start])
    habituation = None if actions == 0 or last_not_below == actions - 1 else last_not_below + 1
    joined = {k: np.concatenate(v) if v else np.zeros((0,)) for k, v in parts.items()}
    return StepCurves(width, joined["mean_reward"], joined["reward_std"], joined["mean_change"],
                      joined["selection"], habituation,
                      {k: np.concatenate(v) for k, v in prefix.items() if v})

