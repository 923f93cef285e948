"""The multi-modal imperative (MMI), the reward with which schemas are learned (Sec. II-4).

"The MMI provides a unit of reward to the robot whenever it can configure and
run to quiescence any control action that responds to a feedback signal,
sigma, directly measuring information from the robot's environment."

Here: one unit for every component of a schema's predicate state that is a
primitive controller with a visual or tactile sigma (see
`dexter_drake.schema.Modality`) and whose predicate enters 1 (quiescence)
between two successive decisions. Proprioceptive controllers (saccade on the
head joints; reach, whose feedback is the palm's kinematic position and whose
stimulus is only its reference) and sub-schemas give nothing: a sub-schema's
own rewarding event is internal to its own MDP. See docs/schemas.md.
"""

from __future__ import annotations

from typing import Sequence

from dexter_drake.predicate import Predicate
from dexter_drake.schema import SchemaSpec

QUIESCENT = Predicate.QUIESCENT.symbol


def quiesced_components(spec: SchemaSpec, previous: str, current: str) -> tuple[int, ...]:
    """Indices of the rewarding components that entered quiescence from `previous` to `current`."""
    _check(spec, previous)
    _check(spec, current)
    return tuple(i for i in spec.rewarding_components()
                 if current[i] == QUIESCENT and previous[i] != QUIESCENT)


def mmi_reward(spec: SchemaSpec, previous: str, current: str) -> float:
    """r_mmi for the state change `previous` -> `current` (e.g. "00" -> "01" gives 1.0).

    Args:
        spec: the schema whose state the keys are.
        previous: the state at the last decision, e.g. "00".
        current: the state now.

    Returns:
        The number of units: one per environment-measuring primitive controller
        that reached quiescence in this change (0.0 if none).
    """
    return float(len(quiesced_components(spec, previous, current)))


def measures_environment(spec: SchemaSpec) -> dict[str, bool]:
    """Component name -> does the MMI reward its quiescence in this schema?"""
    rewarding = set(spec.rewarding_components())
    return {c.name: i in rewarding for i, c in enumerate(spec.components)}


def _check(spec: SchemaSpec, state: str | Sequence[str]) -> None:
    if len(state) != len(spec.components) or any(s not in "X-01" for s in state):
        raise ValueError(f"{state!r} is not a {spec.name} state "
                         f"({len(spec.components)} symbols of X, -, 0, 1)")
