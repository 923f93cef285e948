"""The figures of a run, like the paper's Figs. 3-5, as PNG bytes."""

from __future__ import annotations

import io
import warnings
from typing import Mapping

import numpy as np

from dexter_drake.app.metrics import HABITUATION_LEVEL


#: Most points a curve is drawn with: longer runs are drawn as block means (Agg cannot draw
#: a million-point fill, and a figure of 10^6 actions is no more readable at 10^6 points).
MAX_POINTS = 2000


def _thin(values, limit: int = MAX_POINTS) -> np.ndarray:
    """Block means of a per-step curve (None/NaN ignored), at most `limit` points."""
    v = np.array([np.nan if x is None else x for x in values], float) if isinstance(values, list) \
        else np.asarray(values, float)
    k = -(-len(v) // limit)
    if k <= 1:
        return v
    blocks = np.concatenate([v, np.full((-len(v)) % k, np.nan)]).reshape(-1, k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN block stays NaN
        return np.nanmean(blocks, axis=1)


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
    steps = _thin(np.arange(1, len(summary["mean_reward"]) + 1))
    out = {}
    mean = _thin(rewards.mean(axis=0))
    std = _thin(rewards.std(axis=0))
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
        ax.plot(steps, _thin(summary["mean_variance_change"][name]), lw=1.3, label=name)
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
