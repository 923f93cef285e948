"""Intrinsic rewards for model exploration programs: the paper's and the other families.

The paper's reward (Eq. 4) is

    r_aff(t) = |Sigma(M(a_i, t)) - Sigma(M(a_i, t-1))| - rho,

the (normalised) change in the variance magnitude of the model of the action
just taken, minus a cost rho for every action except NOOP, which costs nothing.
A failed action changes no model, so it earns -rho.

Every family here has the same shape, r = interest / scale - rho (NOOP: 0), and
differs only in its *interest*, a function of one `RewardInput` (the action's
model before and after the update, the features folded in, the action's
history of prediction errors and its execution count). `scale` is the running
maximum of |interest| over the trial, all actions (the paper's normalisation,
Sec. IV-A, applied to each family's own signal, so rho and the optimistic
initial Q value mean the same in every family); r_aff's interest arrives
already normalised by the explorer (`exploration.explore_step`), so it is not
divided again. Covariances that enter a log-determinant are regularised by
`regulariser` times I (model units^2, i.e. perception-resolution units: a
model cannot know a feature better than the resolution it is measured at; a
sample covariance of fewer than d + 1 samples is singular without it).

Rewards are looked up by name with a config mapping (`make_reward("count",
{"beta": 2.0})`), in the manner of explauto's interest models; register a new
family with `register_reward`. docs/rewards.md compares them.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Mapping, Protocol, Sequence

import numpy as np


@dataclasses.dataclass(frozen=True, init=False)
class RewardInput:
    """What an intrinsic reward may look at after one action.

    Attributes:
        action: index of the action taken.
        is_noop: the action was NOOP (no world interaction, no cost).
        success: the action earned MMI reward (its model was updated).
        change: |Sigma-dot| of the action's model, normalised (0 if not updated).
        raw_change: the same before normalisation (model units).
        rho: the action cost.
        features: the features folded into the model, in model (perception-
            resolution) units; None when the model was not updated.
        before: the action's model before the update (None: not available).
        after: the action's model after the update (None: not available).
        executions: executions of the action so far, this one included (n(a)).
        errors: the action's prediction errors of its earlier updates, oldest
            first (this update's is `error`).
        error: this update's prediction error |f - mean(before)|^2 (model
            units^2; NaN when not updated or no model was given).
    """

    action: int
    is_noop: bool
    success: bool
    change: float
    raw_change: float
    rho: float
    features: np.ndarray | None = None
    before: Any = None
    after: Any = None
    executions: int = 0
    errors: tuple[float, ...] = ()
    error: float = float("nan")

    def __init__(self, action: int, is_noop: bool, success: bool, change: float, raw_change: float, rho: float,
                 features: np.ndarray | None = None, before: Any = None, after: Any = None, executions: int = 0,
                 errors: tuple[float, ...] = (), error: float = float("nan")):
        # The dataclass's own frozen __init__ sets each field through object.__setattr__ (twice
        # the cost of the rest of a sampled step's reward); filling __dict__ at once is the same.
        self.__dict__.update(action=action, is_noop=is_noop, success=success, change=change,
                             raw_change=raw_change, rho=rho, features=features, before=before, after=after,
                             executions=executions, errors=errors, error=error)


class IntrinsicReward(Protocol):
    """A reward family: its interest in one step; the reward is interest / scale - rho.

    Attributes:
        name: the registered name.
        needs_models: the interest reads `before`/`after`/`features` (the
            explorer then fetches the models; r_aff and count do not).
        normalise: the explorer divides the interest by its running maximum.
    """

    name: str
    needs_models: bool
    normalise: bool

    def interest(self, x: RewardInput) -> float: ...

    def __call__(self, x: RewardInput) -> float: ...


def reward_of(fn: IntrinsicReward, x: RewardInput, scale: float = 1.0) -> float:
    """interest(x) / scale - rho; NOOP earns 0; scale <= 0 counts as 1."""
    if x.is_noop:
        return 0.0
    v = fn.interest(x)
    if getattr(fn, "normalise", False) and scale > 0.0:
        v = v / scale
    return v - x.rho


def _updated(x: RewardInput) -> bool:
    return x.success and not x.is_noop


def _gaussian(model, regulariser: float) -> tuple[np.ndarray, np.ndarray]:
    c = model.covariance()
    return model.mean(), c + regulariser * np.eye(c.shape[0])


def gaussian_entropy_change(before, after, regulariser: float = 1.0) -> float:
    """(1/2) log det C_after - (1/2) log det C_before (nats), C regularised."""
    _, cb = _gaussian(before, regulariser)
    _, ca = _gaussian(after, regulariser)
    return 0.5 * (np.linalg.slogdet(ca)[1] - np.linalg.slogdet(cb)[1])


def gaussian_kl(after, before, regulariser: float = 1.0) -> float:
    """KL(N_after || N_before), nats: 1/2 [tr(Cb^-1 Ca) + dm' Cb^-1 dm - d + ln det Cb - ln det Ca]."""
    ma, ca = _gaussian(after, regulariser)
    mb, cb = _gaussian(before, regulariser)
    d = ca.shape[0]
    dm = ma - mb
    solve = np.linalg.solve(cb, np.column_stack([ca, dm]))
    value = 0.5 * (np.trace(solve[:, :d]) + float(dm @ solve[:, d]) - d
                   + np.linalg.slogdet(cb)[1] - np.linalg.slogdet(ca)[1])
    return max(float(value), 0.0)


def prediction_error(features: Sequence[float], before) -> float:
    """|f - mean(before)|^2 in model units^2 (the squared error of a forward prediction)."""
    r = np.asarray(features, float) - before.mean()
    return float(r @ r)


def windowed_progress(errors: Sequence[float], window: int) -> float:
    """The decrease of the prediction error over the last `window` errors (newest last).

    mean(older half) - mean(newer half) of the newest 2*floor(k/2) errors, k =
    min(len, window): a signed difference of two equal-sized means, so its
    expectation is zero on a stationary process (explauto's
    |difference of half-window means| has a positive noise floor of order
    sigma / sqrt(window) there). 0 with fewer than two errors.
    """
    k = min(len(errors), int(window))
    half = k // 2
    if half < 1:
        return 0.0
    e = np.asarray(errors[len(errors) - 2 * half:], float)
    return float(e[:half].mean() - e[half:].mean())


class _Family:
    """The reward of a family's interest: `reward_of(self, x)` (scale 1)."""

    def __call__(self, x: RewardInput) -> float:
        return reward_of(self, x)


@dataclasses.dataclass(frozen=True)
class AffordanceReward(_Family):
    """r_aff of Eq. (4) (Hart 2009): |Sigma-dot(M(a))| (normalised) - rho; NOOP earns 0."""

    name: str = "r_aff"
    needs_models: bool = False
    normalise: bool = False

    def interest(self, x: RewardInput) -> float:
        return abs(x.change) if x.success and math.isfinite(x.change) else 0.0


@dataclasses.dataclass(frozen=True)
class EntropyChange(_Family):
    """|d (1/2) log det Sigma(M(a))|: the change in the model's differential entropy, nats.

    Scale-free: multiplying the features by any constant leaves it unchanged
    (with regulariser 0). Source: the entropy of a Gaussian (Cover & Thomas,
    Thm. 8.4.1); the issue's one-dimensional check of r_aff's variance bias.
    """

    regulariser: float = 1.0
    name: str = "entropy_change"
    needs_models: bool = True
    normalise: bool = True

    def interest(self, x: RewardInput) -> float:
        if not _updated(x) or x.before is None or x.after is None:
            return 0.0
        return abs(gaussian_entropy_change(x.before, x.after, self.regulariser))


@dataclasses.dataclass(frozen=True)
class InformationGain(_Family):
    """KL(M_after(a) || M_before(a)), nats: Bayesian surprise (Itti & Baldi, NIPS 2005)."""

    regulariser: float = 1.0
    name: str = "information_gain"
    needs_models: bool = True
    normalise: bool = True

    def interest(self, x: RewardInput) -> float:
        if not _updated(x) or x.before is None or x.after is None:
            return 0.0
        return gaussian_kl(x.after, x.before, self.regulariser)


@dataclasses.dataclass(frozen=True)
class LearningProgress(_Family):
    """The decrease of a's prediction error over a sliding window of its updates.

    LP = mean(e older half) - mean(e newer half) over the last `window` errors
    (`windowed_progress`), e the squared prediction error of each update
    against the model before it (Oudeyer, Kaplan & Hafner 2007, IAC; explauto's
    interest models). Signed, so unbiased on a stationary process.
    """

    window: int = 10
    name: str = "learning_progress"
    needs_models: bool = True
    normalise: bool = True

    def interest(self, x: RewardInput) -> float:
        if not _updated(x) or not math.isfinite(x.error):
            return 0.0
        return windowed_progress(tuple(x.errors) + (x.error,), self.window)


@dataclasses.dataclass(frozen=True)
class PredictionError(_Family):
    """|f - mean(M_before(a))|^2 in resolution units^2: a forward model's error (ICM style).

    Pathak et al. 2017 reward the error of a learned forward model; here the
    forward model is the affordance model's mean. Not a Mahalanobis distance,
    which would divide the outcome's noise away. Its limit on a stationary
    process is tr(Sigma) (1 + 1/n): it never habituates to noise.
    """

    name: str = "prediction_error"
    needs_models: bool = True
    normalise: bool = True

    def interest(self, x: RewardInput) -> float:
        if not _updated(x) or not math.isfinite(x.error):
            return 0.0
        return float(x.error)


@dataclasses.dataclass(frozen=True)
class CountBonus(_Family):
    """beta / sqrt(n(a)): a count-based exploration bonus (Strehl & Littman 2008, MBIE-EB)."""

    beta: float = 1.0
    name: str = "count"
    needs_models: bool = False
    normalise: bool = True

    def interest(self, x: RewardInput) -> float:
        return self.beta / math.sqrt(x.executions) if x.executions > 0 else 0.0

_REGISTRY: dict[str, Callable[[Mapping], IntrinsicReward]] = {}


def register_reward(name: str, factory: Callable[[Mapping], IntrinsicReward]) -> None:
    """Makes a reward available to `make_reward` under `name`."""
    _REGISTRY[name] = factory


def reward_names() -> tuple[str, ...]:
    return tuple(sorted(_REGISTRY))


#: The families this module ships, in the order docs/rewards.md lists them.
FAMILIES = ("r_aff", "entropy_change", "information_gain", "learning_progress", "prediction_error",
            "count")


def make_reward(name: str = "r_aff", config: Mapping | None = None) -> IntrinsicReward:
    """Builds a registered reward; KeyError naming the known ones otherwise."""
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown intrinsic reward {name!r}; known: {', '.join(reward_names())}") from None
    return factory(dict(config or {}))


def _options(cls, checks: Mapping[str, Callable[[float], bool]]):
    """A factory building `cls` from a config of the numeric options in `checks`."""

    def factory(config: Mapping) -> IntrinsicReward:
        unknown = sorted(set(config) - set(checks))
        if unknown:
            known = ", ".join(checks) or "none"
            raise ValueError(f"{cls.name if hasattr(cls, 'name') else cls.__name__} takes options "
                             f"{known}; got {unknown}")
        values = {}
        for key, value in config.items():
            v = float(value)
            if not (math.isfinite(v) and checks[key](v)):
                raise ValueError(f"reward option {key} = {value!r} is out of range")
            values[key] = int(v) if key == "window" else v
        return cls(**values)

    return factory


def _positive(v: float) -> bool:
    return v > 0.0


def _non_negative(v: float) -> bool:
    return v >= 0.0


register_reward("r_aff", _options(AffordanceReward, {}))
register_reward("entropy_change", _options(EntropyChange, {"regulariser": _non_negative}))
register_reward("information_gain", _options(InformationGain, {"regulariser": _non_negative}))
register_reward("learning_progress", _options(LearningProgress, {"window": lambda v: v >= 2 and v == int(v)}))
register_reward("prediction_error", _options(PredictionError, {}))
register_reward("count", _options(CountBonus, {"beta": _positive}))
