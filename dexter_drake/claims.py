"""The paper's claims as data: what Hart (2009, Sec. IV-B) says, and how each is measured.

A claim has an id, the paper's words, the paper's value or range (None when
the paper gives only a direction), and two functions of a set of trials (one
seed's run of an experiment, `Trials`):

* `estimate`: the magnitude the paper reports (a habituation step, a count),
  or, for a pure ordering, the smallest of its differences;
* `contrasts`: per trial, the differences that must be > 0 for the claim's
  direction to hold (e.g. blue's selection rate minus red's over actions
  26-35). None for a claim that is only a magnitude.

Indices: a "step" k is the k-th action counted from 0, so "habituated at step
k" means after k actions, which is how the paper counts ("after 20-30
actions"). Windows below are written in actions, 1-based and inclusive, as
the paper does ("actions 26-35" are steps 25..34).

The statistics over many seeds and the verdict rule are in
`dexter_drake.claims_stats`.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Mapping, Sequence

import numpy as np

#: The mean reward below which a program counts as habituated (r_aff units).
HABITUATION_LEVEL = 0.05

#: A point value of the paper counts as met by a seed within this relative distance
#: (the issue's "within 30 %"); the verdict itself uses the interval.
POINT_TOLERANCE = 0.30


def habituation_step(mean_reward: Sequence[float], level: float = HABITUATION_LEVEL,
                     start: int = 0, stop: int | None = None) -> int | None:
    """The first step k >= start after which the mean reward stays below `level` up to
    `stop` (exclusive; default: the end). None: never."""
    r = np.asarray(mean_reward, float)[:stop]
    below = r < level
    for k in range(start, len(r)):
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


@dataclasses.dataclass(frozen=True)
class Trials:
    """One seed's trials of one experiment, as stacked arrays.

    Attributes:
        names: the action names, NOOP last.
        action: (T, steps) action index per step.
        reward: (T, steps) intrinsic reward per step.
        change: (T, steps, n) normalised |Sigma-dot| per model per step.
        first_quiescence_execution: (T, n) executions before first quiescence (-1: never).
        executions: (T, n + 1) executions per action.
    """

    names: tuple[str, ...]
    action: np.ndarray
    reward: np.ndarray
    change: np.ndarray
    first_quiescence_execution: np.ndarray
    executions: np.ndarray

    @classmethod
    def from_results(cls, names: Sequence[str], results: Sequence[Mapping[str, np.ndarray]]) -> "Trials":
        """From the per-trial dictionaries of a run (Diagram or plain loop)."""
        def stack(k):
            return np.stack([np.asarray(r[k]) for r in results])
        return cls(tuple(names), stack("action"), stack("reward").astype(float), stack("change").astype(float),
                   stack("first_quiescence_execution"), stack("executions"))

    def subset(self, index: Sequence[int]) -> "Trials":
        """The trials at `index` (with repeats: a bootstrap resample)."""
        i = np.asarray(index, int)
        return Trials(self.names, self.action[i], self.reward[i], self.change[i],
                      self.first_quiescence_execution[i], self.executions[i])

    @property
    def count(self) -> int:
        return self.action.shape[0]

    @property
    def steps(self) -> int:
        return self.action.shape[1]

    def index(self, name: str) -> int:
        return self.names.index(name)


@dataclasses.dataclass(frozen=True)
class Claim:
    """One claim of the paper and how it is measured.

    Attributes:
        id: e.g. "table.habituation".
        experiment: the experiment it is measured on.
        text: the paper's words (or their content), with the source.
        paper: the paper's value (a number) or range ([low, high]); None: a direction only.
        unit: what `estimate` is in.
        estimate: the measured magnitude on one seed's trials (NaN: undefined).
        contrasts: per trial, (T, k) values that must be > 0 for the direction; None:
            a magnitude only.
        measure: what `estimate` and `contrasts` are, in words.
    """

    id: str
    experiment: str
    text: str
    paper: float | tuple[float, float] | None
    unit: str
    estimate: Callable[[Trials], float]
    contrasts: Callable[[Trials], np.ndarray] | None
    measure: str

    def paper_range(self) -> tuple[float, float] | None:
        """The paper's value as [low, high] (a point is [v, v])."""
        if self.paper is None:
            return None
        if isinstance(self.paper, (tuple, list)):
            return float(self.paper[0]), float(self.paper[1])
        return float(self.paper), float(self.paper)

    def magnitude_holds(self, value: float) -> bool | None:
        """One seed's estimate against the paper: inside the range (a point: within
        POINT_TOLERANCE). None when the paper gives no value."""
        r = self.paper_range()
        if r is None:
            return None
        if not np.isfinite(value):
            return False
        lo, hi = r
        if lo == hi:
            return abs(value - lo) <= POINT_TOLERANCE * abs(lo)
        return lo <= value <= hi


# -- measures ------------------------------------------------------------------

def _window(x: np.ndarray, first: int, last: int) -> np.ndarray:
    """Per trial, the mean of x (T, steps) over actions first..last (1-based, inclusive);
    NaN when the run is shorter than the window."""
    if last > x.shape[1]:
        return np.full(x.shape[0], np.nan)
    return x[:, first - 1:last].mean(axis=1)


def _habituation(start: int = 0, stop: int | None = None, censor: bool = True) -> Callable[[Trials], float]:
    """The habituation step of the trials' mean reward, from `start` up to `stop`
    (a run that never settles counts as settling at its end, so the figure is a lower bound)."""
    def f(t: Trials) -> float:
        end = t.steps if stop is None else stop
        k = habituation_step(t.reward.mean(axis=0), start=start, stop=end)
        return float(end if k is None and censor else (np.nan if k is None else k)) - start
    return f


def _below_level(first: int, last: int) -> Callable[[Trials], np.ndarray]:
    """Per trial, how far the mean reward over actions first..last is below the level."""
    return lambda t: (HABITUATION_LEVEL - _window(t.reward, first, last))[:, None]


def _count(t: Trials, name: str) -> np.ndarray:
    """Per trial, executions before the model's first quiescence (NaN: never)."""
    c = t.first_quiescence_execution[:, t.index(name)].astype(float)
    return np.where(c >= 0, c, np.nan)


def _mean_count(name: str) -> Callable[[Trials], float]:
    def f(t: Trials) -> float:
        c = _count(t, name)
        return float(np.nanmean(c)) if np.isfinite(c).any() else float("nan")
    return f


def _ordered(values: Callable[[Trials, str], np.ndarray], names: Sequence[str]) -> Callable[[Trials], np.ndarray]:
    """Per trial, the successive differences values[i + 1] - values[i] (all > 0: ordered)."""
    def f(t: Trials) -> np.ndarray:
        v = [values(t, n) for n in names]
        return np.stack([v[i + 1] - v[i] for i in range(len(v) - 1)], axis=1)
    return f


def _min_mean_difference(contrasts: Callable[[Trials], np.ndarray]) -> Callable[[Trials], float]:
    def f(t: Trials) -> float:
        c = contrasts(t)
        m = np.array([np.nanmean(c[:, j]) if np.isfinite(c[:, j]).any() else np.nan for j in range(c.shape[1])])
        return float(np.min(m)) if np.all(np.isfinite(m)) else float("nan")
    return f


def _executions(t: Trials, name: str) -> np.ndarray:
    return t.executions[:, t.index(name)].astype(float)


def _selection(t: Trials, name: str, first: int, last: int) -> np.ndarray:
    return _window((t.action == t.index(name)).astype(float), first, last)


def _mean_change(t: Trials, name: str) -> np.ndarray:
    return t.change[:, :, t.index(name)]


ST, RT = "SEARCHTRACK(green)", "REACHTOUCH(green)"
RED, YELLOW, BLUE = "REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(blue)"
BALLS = (RED, YELLOW, BLUE)


def _switch_step(t: Trials) -> float:
    k = overtake_step(_mean_change(t, ST).mean(axis=0), _mean_change(t, RT).mean(axis=0))
    return float("nan") if k is None else float(k)


def _switch_contrasts(t: Trials) -> np.ndarray:
    """SEARCHTRACK's change larger over actions 1-4, REACHTOUCH's over actions 7-20."""
    early = _window(_mean_change(t, ST) - _mean_change(t, RT), 1, 4)
    late = _window(_mean_change(t, RT) - _mean_change(t, ST), 7, 20)
    return np.stack([early, late], axis=1)


def _novelty(t: Trials) -> np.ndarray:
    return (_selection(t, BLUE, 26, 35) - _selection(t, RED, 26, 35))[:, None]


def _blue_habituation_contrasts(t: Trials) -> np.ndarray:
    """Reward over actions 26-35 (blue new) above that over 41-50 (blue habituated)."""
    return (_window(t.reward, 26, 35) - _window(t.reward, 41, 50))[:, None]


def _surprise_contrasts(t: Trials) -> np.ndarray:
    """Red chosen more and reward higher over 51-60 than 41-50; reward lower again over 81-100."""
    return np.stack([_selection(t, RED, 51, 60) - _selection(t, RED, 41, 50),
                     _window(t.reward, 51, 60) - _window(t.reward, 41, 50),
                     _window(t.reward, 51, 60) - _window(t.reward, 81, 100)], axis=1)


def _surprise_estimate(t: Trials) -> float:
    return float(np.mean(_window(t.reward, 51, 60) - _window(t.reward, 41, 50)))


_ORDER = _ordered(_count, BALLS)
_ENGAGEMENT = _ordered(_executions, BALLS)

#: Every claim, in the order of the paper's Sec. IV-B.
CLAIMS: tuple[Claim, ...] = (
    Claim("table.habituation", "table",
          "Fig. 3(a): the reward becomes negligible after 20-30 actions", (20, 30), "step",
          _habituation(), _below_level(31, 40),
          "first step after which the 25-trial mean r_aff stays < 0.05 (end of run if never); "
          "direction: the mean reward over actions 31-40 is below 0.05"),
    Claim("table.switch", "table",
          "Fig. 3(b): SEARCHTRACK's change in variance is larger first; after five or six actions "
          "REACHTOUCH's is larger", (5, 6), "step",
          _switch_step, _switch_contrasts,
          "first step at which REACHTOUCH's mean change rises above SEARCHTRACK's; direction: "
          "SEARCHTRACK's mean change larger over actions 1-4 and REACHTOUCH's over actions 7-20"),
    Claim("three.habituation", "three-objects",
          "Fig. 4(a): the reward becomes negligible after 30-40 actions", (30, 40), "step",
          _habituation(), _below_level(41, 50),
          "as table.habituation; direction: mean reward over actions 41-50 below 0.05"),
    Claim("three.order", "three-objects",
          "Fig. 4(c): the time a model takes to quiesce grows with its ball's variance: red < yellow < blue",
          None, "executions", _min_mean_difference(_ORDER), _ORDER,
          "smaller of (yellow - red, blue - yellow) executions before first quiescence, per trial where "
          "both quiesced"),
    *(Claim(f"three.counts.{c}", "three-objects",
            f"Fig. 4(c): about {v} actions of {c} before its model quiesces (7 / 20 / 27)", float(v),
            "executions", _mean_count(name), None,
            f"mean executions of {name} up to its first quiescence, over trials where it quiesced")
      for c, v, name in (("red", 7, RED), ("yellow", 20, YELLOW), ("blue", 27, BLUE))),
    Claim("three.engagement", "three-objects",
          "Sec. IV-B: the robot engages the blue ball more than the yellow, the yellow more than the red",
          None, "executions", _min_mean_difference(_ENGAGEMENT), _ENGAGEMENT,
          "smaller of (yellow - red, blue - yellow) executions per trial"),
    Claim("novel.early_habituation", "novel-surprise",
          "Fig. 5(a): the reward is negligible during the first 5-10 actions", (5, 10), "step",
          _habituation(0, 25), _below_level(11, 25),
          "first step after which the mean r_aff stays < 0.05 until the blue ball appears (step 25); "
          "direction: mean reward over actions 11-25 below 0.05"),
    Claim("novel.novelty", "novel-surprise",
          "Fig. 5(b): the blue ball is engaged once it appears after 25 actions, more than the habituated red one",
          None, "selection rate", lambda t: float(np.mean(_novelty(t))), _novelty,
          "blue's selection rate minus red's over actions 26-35"),
    Claim("novel.blue_habituation", "novel-surprise",
          "Fig. 5(a): the robot habituates on the blue ball after about 25 more actions", 25.0, "actions",
          _habituation(25, 50, censor=False), _blue_habituation_contrasts,
          "first step >= 25 after which the mean r_aff stays < 0.05 until step 50, minus 25 (undefined if never); "
          "direction: mean reward over actions 26-35 above that over 41-50"),
    Claim("novel.surprise", "novel-surprise",
          "Fig. 5: the red ball, moved after 50 actions, is engaged again, the reward rises, and the robot "
          "habituates again", None, "reward", _surprise_estimate, _surprise_contrasts,
          "mean reward over actions 51-60 minus 41-50; direction: that, red's selection rate 51-60 over "
          "41-50, and the reward over 51-60 above 81-100"),
)


def claims_of(experiment: str) -> tuple[Claim, ...]:
    """The claims measured on one experiment."""
    return tuple(c for c in CLAIMS if c.experiment == experiment)


def claim(claim_id: str) -> Claim:
    """The claim with this id; KeyError naming the known ones."""
    for c in CLAIMS:
        if c.id == claim_id:
            return c
    raise KeyError(f"unknown claim {claim_id!r}; known: {', '.join(c.id for c in CLAIMS)}")
