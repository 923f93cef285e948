"""The figures of a run, like the paper's Figs. 3-5, as PNG bytes.

Every figure names the experiment and the mode in its title, shows the spread
over trials (a ±1 std band of the reward, a 25-75 % band of the variance change,
or error bars), draws each behaviour in the colour
of the ball it acts on (`dexter_drake.colours`; solid REACHTOUCH, dashed
SEARCHTRACK when two share a colour), and puts the paper's reported values
(`run_config.PAPER`, carried in `summary["paper"]`) beside the measured ones
where the paper gives them. Scenario events (a ball appearing, a ball moved)
are marked where they happen (`scenario_events`).
"""

from __future__ import annotations

import dataclasses
import io
import warnings
from typing import Mapping, Sequence

import numpy as np

from dexter_drake.app.metrics import HABITUATION_LEVEL
from dexter_drake.colours import COLOURS
from dexter_drake.step_curves import bin_steps

#: Colour of what no ball stands for (NOOP, the mean reward), and of the paper's values.
NEUTRAL = "0.25"
PAPER_COLOUR = "black"
FIGURE_NAMES = ("fig_reward.png", "fig_variance_change.png", "fig_quiescence.png")


#: The quantiles over trials the variance-change figure's band spans, %.
BAND_PERCENTILES = (25, 75)

#: How each magnitude Sigma(M) and normalisation reads on the variance-change axis.
_MAGNITUDE_LABELS = {"trace": "|Δ tr C|", "log_trace": "|Δ log tr C|", "geometric": "|Δ det(C)^(1/d)|",
                     "frobenius": "|Δ ‖C‖_F|", "std_sum": "|Δ Σ sqrt(C_ii)|"}
_NORMALISATION_LABELS = {"none": "", "running_max": " / running max, all models",
                         "running_max_data": " / running max after the prior, all models",
                         "per_model": " / the model's own running max"}


def change_label(measure: Mapping | None) -> str:
    """The variance-change axis label of a run's `summary["variance_change"]` ({"magnitude",
    "normalisation"}: what the program measured); "|ΔΣ|" when the summary does not say."""
    if not measure:
        return "|ΔΣ|"
    magnitude, normalisation = measure.get("magnitude"), measure.get("normalisation")
    return (_MAGNITUDE_LABELS.get(magnitude, f"|ΔΣ| ({magnitude})")
            + _NORMALISATION_LABELS.get(normalisation, f" ({normalisation})"))


@dataclasses.dataclass(frozen=True)
class Event:
    """Something the scenario does to the scene after an action (1-based step count).

    Attributes:
        after: the number of actions after which it happens.
        label: what happens, e.g. "blue ball appears".
        colour: the colour class of the ball concerned.
    """

    after: int
    label: str
    colour: str


def scenario_events(scenario) -> list[Event]:
    """The appearances and displacements of a Scenario's objects, in time order."""
    out = []
    for obj in scenario.objects:
        kind = obj.colour
        if getattr(obj, "appears_after", None):
            out.append(Event(int(obj.appears_after), f"{kind} ball appears", kind))
        for move in getattr(obj, "displacements", None) or ():
            out.append(Event(int(move.after), f"{kind} ball moved", kind))
    return sorted(out, key=lambda e: e.after)


def behaviour_colour(name: str) -> str:
    """The matplotlib colour of a behaviour: its ball's rendering colour, e.g.
    "REACHTOUCH(red)" -> the red class's RGB; grey when it names no colour class."""
    for c in COLOURS.values():
        if f"({c.name})" in name:
            r, g, b, _ = c.rgba
            return f"#{round(255 * r):02x}{round(255 * g):02x}{round(255 * b):02x}"
    return NEUTRAL


def _line_style(name: str) -> str:
    return "--" if name.startswith("SEARCHTRACK") else "-"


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


def _title(summary: Mapping, what: str) -> str:
    return f"{summary['experiment']} ({summary['mode']} mode, {summary['trials']} trials): {what}"


def _mark_events(ax, events: Sequence[Event]) -> None:
    for e in events:
        ax.axvline(e.after + 0.5, color=behaviour_colour(f"({e.colour})"), ls=":", lw=1.4)
        ax.annotate(e.label, (e.after + 0.5, 1.0), xycoords=("data", "axes fraction"), rotation=90,
                    va="top", ha="right", fontsize=7, color=NEUTRAL)


def _paper_span(ax, span, label: str) -> None:
    """The paper's reported range of actions (a pair) or action (a number) as a hatched band."""
    lo, hi = (span, span) if isinstance(span, (int, float)) else span
    ax.axvspan(lo - 0.5, hi + 0.5, facecolor="none", edgecolor=PAPER_COLOUR, alpha=0.45, hatch="///",
               lw=0, label=label)


def figures(summary: Mapping, arrays: Mapping[str, np.ndarray] | np.ndarray,
            events: Sequence[Event] = ()) -> dict[str, bytes]:
    """PNG bytes of the Figs. 3-5-like plots, by file name (arguments as `draw`)."""
    drawn = draw(summary, arrays, events)
    import matplotlib.pyplot as plt

    out = {}
    for name, fig in drawn.items():
        out[name] = _png(fig)
        plt.close(fig)
    return out


def draw(summary: Mapping, arrays: Mapping[str, np.ndarray] | np.ndarray,
         events: Sequence[Event] = ()) -> dict:
    """The Figs. 3-5-like plots as matplotlib Figures, by file name (the caller closes them).

    Args:
        summary: the run's summary.json dictionary (`metrics.summarise`).
        arrays: the run's per-trial arrays as in trials.npz ("reward": trials x
            actions, "change": trials x actions x programs, "first_quiescence_execution":
            trials x programs); an array alone is the rewards. "reward" and "change"
            are used only where they match the summary's curves (unbinned); else the
            summary's curves are drawn, without the spread of the change.
        events: the scenario's events to mark (`scenario_events`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if isinstance(arrays, np.ndarray):
        arrays = {"reward": arrays}
    paper = summary.get("paper") or {}
    names = list(summary["action_names"][:-1])
    points, width = len(summary["mean_reward"]), int(summary.get("curve_bin", 1))
    steps = _thin(np.arange(1, points + 1) if width == 1 else bin_steps(int(summary["actions"]), width))
    out = {}

    # Per-step arrays are drawn where they match the summary's curves (an unbinned run);
    # a binned summary is drawn from its own curves (trials.npz need not be read).
    rewards = arrays.get("reward")
    if rewards is not None and np.shape(rewards)[-1] == points:
        rewards = np.asarray(rewards, float)
        mean, std = _thin(rewards.mean(axis=0)), _thin(rewards.std(axis=0))
    else:
        mean, std = _thin(summary["mean_reward"]), _thin(summary["reward_std"])
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    ax.fill_between(steps, mean - std, mean + std, color=NEUTRAL, alpha=0.2, lw=0, label="±1 std over trials")
    ax.plot(steps, mean, color=NEUTRAL, lw=1.5, label="mean r_aff")
    ax.axhline(HABITUATION_LEVEL, color="grey", ls=":", lw=1)
    if "habituation_actions" in paper:
        _paper_span(ax, paper["habituation_actions"], "Hart (2009): habituated")
    if summary.get("habituation_step") is not None:
        ax.axvline(summary["habituation_step"] + 1, color=NEUTRAL, ls="--", lw=1, label="measured: habituated")
    _mark_events(ax, events)
    ax.set(xlabel="action", ylabel="r_aff", title=_title(summary, "reward per action"))
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    out["fig_reward.png"] = fig

    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    change = arrays.get("change")
    banded = change is not None and np.shape(change)[1] == points  # per-step changes of an unbinned run
    for i, name in enumerate(names):
        colour = behaviour_colour(name)
        values = _thin(summary["mean_variance_change"][name])
        ax.plot(steps, values, color=colour, ls=_line_style(name), lw=1.4, label=name)
        if banded:  # a quantile band: |change| >= 0, and so is every quantile of it
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a step no trial updated: NaN
                low, high = np.nanpercentile(np.asarray(change, float)[:, :, i], BAND_PERCENTILES, axis=0)
            ax.fill_between(steps, _thin(low), _thin(high), color=colour, alpha=0.15, lw=0)
    if "reachtouch_overtakes_searchtrack_after_actions" in paper:
        _paper_span(ax, paper["reachtouch_overtakes_searchtrack_after_actions"],
                    "Hart (2009): REACHTOUCH overtakes")
    _mark_events(ax, events)
    what = (" (band: {}-{} % of trials)".format(*BAND_PERCENTILES) if banded else
            f" (means of {width} actions)" if width > 1 else "")
    ax.set(xlabel="action", ylabel=change_label(summary.get("variance_change")) + what,
           title=_title(summary, "change in model variance"))
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    out["fig_variance_change.png"] = fig

    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    first = arrays.get("first_quiescence_execution")
    counts, errors = [], []
    for i, name in enumerate(names):
        counts.append(summary["actions_before_quiescence"][name] or 0.0)
        done = None if first is None else np.asarray(first)[:, i]
        errors.append(float(done[done >= 0].std()) if done is not None and (done >= 0).any() else 0.0)
    x = np.arange(len(names))
    ax.bar(x, counts, color=[behaviour_colour(n) for n in names], yerr=errors, capsize=4,
           error_kw={"ecolor": NEUTRAL, "lw": 1}, label="measured (±1 std over trials)")
    paper_counts = paper.get("actions_before_quiescence") or {}
    px = [i for i, n in enumerate(names) if n in paper_counts]
    if px:
        ax.scatter(px, [paper_counts[names[i]] for i in px], marker="D", color=PAPER_COLOUR, zorder=3,
                   label="Hart (2009)")
    for i, name in enumerate(names):
        quiesced = summary.get("quiesced_trials", {}).get(name)
        if quiesced is not None:
            ax.annotate(f"{quiesced}/{summary['trials']}", (i, 0), xytext=(0, 2), textcoords="offset points",
                        ha="center", fontsize=7, color="white")
    ax.set_xticks(x, [n.replace("(", "\n(") for n in names], fontsize=8)
    ax.set(ylabel="executions", title=_title(summary, "actions before quiescence"))
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    out["fig_quiescence.png"] = fig
    return out
