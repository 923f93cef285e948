"""Intrinsic rewards for model exploration programs, pluggable by name.

The paper's reward (Eq. 4) is

    r_aff(t) = |Sigma(M(a_i, t)) - Sigma(M(a_i, t-1))| - rho,

the (normalised) change in the variance magnitude of the model of the action
just taken, minus a cost rho for every action except NOOP, which costs nothing.
A failed action changes no model, so it earns -rho.

Rewards are looked up by name with a config mapping (`make_reward("r_aff",
{})`), in the manner of explauto's interest models, so a later issue can add
others (learning progress, prediction error, ...) without touching the
explorer: register a factory with `register_reward`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping, Protocol


@dataclasses.dataclass(frozen=True)
class RewardInput:
    """What an intrinsic reward may look at after one action.

    Attributes:
        action: index of the action taken.
        is_noop: the action was NOOP (no world interaction, no cost).
        success: the action earned MMI reward (its model was updated).
        change: |Sigma-dot| of the action's model, normalised (0 if not updated).
        raw_change: the same before normalisation (model units).
        rho: the action cost.
    """

    action: int
    is_noop: bool
    success: bool
    change: float
    raw_change: float
    rho: float


class IntrinsicReward(Protocol):
    """A reward: a pure function of one `RewardInput`."""

    name: str

    def __call__(self, x: RewardInput) -> float: ...


@dataclasses.dataclass(frozen=True)
class AffordanceReward:
    """r_aff of Eq. (4): |change in variance| - rho; NOOP earns 0."""

    name: str = "r_aff"

    def __call__(self, x: RewardInput) -> float:
        if x.is_noop:
            return 0.0
        change = abs(x.change) if x.success and math.isfinite(x.change) else 0.0
        return change - x.rho


_REGISTRY: dict[str, Callable[[Mapping], IntrinsicReward]] = {}


def register_reward(name: str, factory: Callable[[Mapping], IntrinsicReward]) -> None:
    """Makes a reward available to `make_reward` under `name`."""
    _REGISTRY[name] = factory


def reward_names() -> tuple[str, ...]:
    return tuple(sorted(_REGISTRY))


def make_reward(name: str = "r_aff", config: Mapping | None = None) -> IntrinsicReward:
    """Builds a registered reward; KeyError naming the known ones otherwise."""
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown intrinsic reward {name!r}; known: {', '.join(reward_names())}") from None
    return factory(dict(config or {}))


def _make_affordance_reward(config: Mapping) -> IntrinsicReward:
    if config:
        raise ValueError(f"r_aff takes no options, got {sorted(config)}")
    return AffordanceReward()


register_reward("r_aff", _make_affordance_reward)
