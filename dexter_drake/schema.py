"""Behavioural schemas as MDPs over predicate states (Hart 2009, Sec. II-3, II-4 and Fig. 2).

A schema is a program whose state is the vector of predicates (Eq. 1) of the
controllers and sub-schemas it uses, and whose actions are control laws:
primitive controllers, prioritised composites c_inf ◁ c_sup, and sub-schemas.
Each schema is organised around one rewarding control event of the
multi-modal imperative (MMI, `dexter_drake.mmi`): for SEARCHTRACK the
quiescence of c_track, for REACHTOUCH the quiescence of c_touch.

This module is data and plain functions, with no Drake: the state and action
definitions, the Fig. 2 reference policies and transition graphs, the schema's
own predicate (X/-/0/1), and the termination/outcome rules. The Drake system
that runs a schema is `dexter_drake.systems.schema_policy`; learning is in
`dexter_drake.schema_learning`.

States are written as in the paper, one symbol per component in the order of
`SchemaSpec.components`, e.g. "0-" for SEARCHTRACK = (p_saccade p_track).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Mapping, Sequence

import numpy as np

from dexter_drake.predicate import Predicate, state_symbol

#: The composition symbol of the paper, c_inf ◁ c_sup.
COMPOSE = "◁"


class Modality(str, enum.Enum):
    """What a component's feedback signal sigma measures (decides the MMI reward)."""

    VISUAL = "visual"  # camera images: measures the environment
    TACTILE = "tactile"  # fingertip forces: measures the environment
    PROPRIOCEPTIVE = "proprioceptive"  # the robot's own joints / kinematics
    SCHEMA = "schema"  # a sub-schema: its own reward is internal to it

    @property
    def measures_environment(self) -> bool:
        """True for the modalities the MMI rewards (paper, Sec. II-4)."""
        return self in (Modality.VISUAL, Modality.TACTILE)


class Outcome(str, enum.Enum):
    """How a schema execution ended."""

    SUCCESS = "success"  # the rewarding control event happened (MMI reward)
    FAILURE = "failure"  # the program reached an attractor without reward
    UNDEFINED = "undefined"  # no target stimulus: the environment does not afford it


#: Numeric codes of outcomes for Drake ports (0: still running or idle).
OUTCOME_CODES = {None: 0.0, Outcome.SUCCESS: 1.0, Outcome.FAILURE: 2.0, Outcome.UNDEFINED: 3.0}


def outcome_from_code(code: float) -> Outcome | None:
    """Inverse of `OUTCOME_CODES`; NaN or unknown codes read as None (running)."""
    if not math.isfinite(code):
        return None
    for outcome, value in OUTCOME_CODES.items():
        if value == round(code):
            return outcome
    return None


@dataclasses.dataclass(frozen=True)
class Component:
    """One entry of a schema's predicate state.

    Attributes:
        name: short name used in states and actions, e.g. "track".
        modality: what the component's sigma measures; the MMI rewards the
            quiescence of VISUAL and TACTILE primitive controllers.
        controller: the control-basis potential it runs ("saccade", "track",
            "reach", "touch"), or the sub-schema's name for SCHEMA components.
        description: what the controller does, for docs and graphs.
        always_defined: its sigma is always measured (the head's joints for
            the saccade), so a "-" from it can only mean that the controller
            has not set itself up yet (the saccade before its first target).
    """

    name: str
    modality: Modality
    controller: str
    description: str = ""
    always_defined: bool = False

    @property
    def is_schema(self) -> bool:
        return self.modality == Modality.SCHEMA


@dataclasses.dataclass(frozen=True)
class SchemaAction:
    """A control law the schema can run: one component or a prioritised composite.

    Attributes:
        members: component names in priority order, inferior first:
            ("saccade", "track") is c_saccade ◁ c_track (track superior).
    """

    members: tuple[str, ...]

    @property
    def name(self) -> str:
        """"saccade◁track" for a composite, the component name for a primitive."""
        return COMPOSE.join(self.members)


@dataclasses.dataclass(frozen=True)
class OutcomeRule:
    """A termination rule: when the state matches `pattern`, the schema ends.

    Attributes:
        pattern: one character per component: a predicate symbol (X, -, 0, 1),
            "?" for any value, or a bracketed set such as "[X-]".
        outcome: what ending in such a state means.
        reason: a sentence for docs and graphs.
    """

    pattern: str
    outcome: Outcome
    reason: str = ""


@dataclasses.dataclass(frozen=True)
class SchemaSpec:
    """A behavioural schema: components, actions, reference policy and outcome rules.

    Attributes:
        name: "SEARCHTRACK" or "REACHTOUCH".
        components: the predicate state, in order (p_1 ... p_n).
        actions: the control laws available (Q-table columns, in order).
        rules: termination rules, checked in order at every decision.
        stimulus: the component whose "-" means that no target stimulus is
            seen; used to tell UNDEFINED from FAILURE when the time limit ends
            an execution.
        reference_policy: Fig. 2's greedy action in each of its states.
        reference_transitions: Fig. 2's transition graph as (from, action,
            to) triples, for drawing and for docs.
        time_limit: default limit of one execution, s of simulated time.
        description: one sentence.
    """

    name: str
    components: tuple[Component, ...]
    actions: tuple[SchemaAction, ...]
    rules: tuple[OutcomeRule, ...]
    stimulus: str
    reference_policy: Mapping[str, str]
    reference_transitions: tuple[tuple[str, str, str], ...]
    time_limit: float
    description: str = ""

    def __post_init__(self):
        names = self.component_names
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: duplicate component names {names}")
        for action in self.actions:
            for m in action.members:
                if m not in names:
                    raise ValueError(f"{self.name}: action {action.name} uses unknown component {m!r}")
        for rule in self.rules:
            _parse_pattern(rule.pattern, len(names))
        if self.stimulus not in names:
            raise ValueError(f"{self.name}: stimulus {self.stimulus!r} is not a component")
        for state, action in self.reference_policy.items():
            check_state_key(state, len(names))
            self.action_index(action)
        for s, a, t in self.reference_transitions:
            check_state_key(s, len(names))
            check_state_key(t, len(names))
            self.action_index(a)

    @property
    def component_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.components)

    @property
    def action_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.actions)

    @property
    def initial_state(self) -> str:
        """The state before anything runs: all X, e.g. "XX"."""
        return Predicate.UNKNOWN.symbol * len(self.components)

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(f"{self.name} has no component {name!r}; it has {', '.join(self.component_names)}")

    def component_index(self, name: str) -> int:
        return self.component_names.index(self.component(name).name)

    def action_index(self, name: str) -> int:
        try:
            return self.action_names.index(name)
        except ValueError:
            raise KeyError(f"{self.name} has no action {name!r}; it has {', '.join(self.action_names)}") from None

    def action_label(self, action: int | str) -> str:
        """The paper's notation: "c_saccade ◁ c_track"; a sub-schema in capitals."""
        a = self.actions[action if isinstance(action, int) else self.action_index(action)]
        parts = [self.component(m).controller if self.component(m).is_schema else f"c_{m}"
                 for m in a.members]
        return f" {COMPOSE} ".join(parts)

    def rewarding_components(self) -> tuple[int, ...]:
        """Indices of the components whose quiescence is an MMI reward in this schema.

        Primitive controllers whose sigma measures the environment; sub-schemas
        are excluded because their reward is internal to their own MDP.
        """
        return tuple(i for i, c in enumerate(self.components)
                     if not c.is_schema and c.modality.measures_environment)

    def running_mask(self, action: int) -> np.ndarray:
        """Bool per component: does running `action` run that component?"""
        members = set(self.actions[action].members)
        return np.array([c.name in members for c in self.components], dtype=bool)

    def outcome(self, state: str) -> OutcomeRule | None:
        """The first termination rule matching `state`, or None (keep running)."""
        for rule in self.rules:
            if matches(rule.pattern, state):
                return rule
        return None

    def reference_action(self, state: str) -> str | None:
        """Fig. 2's action in `state` (None where Fig. 2 says nothing)."""
        return self.reference_policy.get(state)


def check_state_key(state: str, n: int) -> str:
    """Raises ValueError unless `state` is n predicate symbols."""
    if len(state) != n or any(s not in "X-01" for s in state):
        raise ValueError(f"{state!r} is not a state of {n} predicate symbols (X, -, 0, 1)")
    return state


def _parse_pattern(pattern: str, n: int) -> list[set[str]]:
    """"?1[X-]" -> [{X,-,0,1}, {1}, {X,-}]; ValueError on a malformed pattern."""
    out: list[set[str]] = []
    i = 0
    while i < len(pattern):
        ch = pattern[i]
        if ch == "?":
            out.append(set("X-01"))
        elif ch == "[":
            end = pattern.find("]", i)
            chars = set(pattern[i + 1:end]) if end > i else set()
            if end < 0 or not chars or not chars <= set("X-01"):
                raise ValueError(f"bad pattern {pattern!r}")
            out.append(chars)
            i = end
        elif ch in "X-01":
            out.append({ch})
        else:
            raise ValueError(f"bad pattern {pattern!r}: {ch!r}")
        i += 1
    if len(out) != n:
        raise ValueError(f"pattern {pattern!r} has {len(out)} positions, the state has {n}")
    return out


def matches(pattern: str, state: str) -> bool:
    """Does `state` (e.g. "X1-") match `pattern` (e.g. "?1[X-]")?"""
    sets = _parse_pattern(pattern, len(state))
    return all(s in allowed for s, allowed in zip(state, sets))


def state_key(predicates: Sequence[float]) -> str:
    """The state key of a predicate vector read from a port (NaN/junk reads as X)."""
    return state_symbol(predicates)


def schema_predicate(running: bool, outcome: Outcome | None) -> Predicate:
    """The schema's own predicate, so that schemas nest (Sec. II-3).

    X when not running; 0 while running; 1 on success (the rewarding event,
    an attractor of the value function); "-" when the execution ended without
    reward, either because no stimulus was found (UNDEFINED) or because the
    program quiesced without the rewarding event (FAILURE): in Eq. (1)'s words,
    the environment does not afford the action at that time.
    """
    if outcome == Outcome.SUCCESS:
        return Predicate.QUIESCENT
    if outcome in (Outcome.FAILURE, Outcome.UNDEFINED):
        return Predicate.UNDEFINED
    return Predicate.TRANSIENT if running else Predicate.UNKNOWN


# ---------------------------------------------------------------------------
# The two schemas of Fig. 2.

SACCADE = Component("saccade", Modality.PROPRIOCEPTIVE, "saccade",
                    "moves the pan/tilt head to unexplored gaze directions; sigma = head joints",
                    always_defined=True)
TRACK = Component("track", Modality.VISUAL, "track",
                  "centres the colour blob in both images; sigma = image centroids u")
REACH = Component("reach", Modality.PROPRIOCEPTIVE, "reach",
                  "moves the palm to the triangulated target; sigma = the palm position from "
                  "the arm's kinematics, the stereo target x is its reference")
TOUCH = Component("touch", Modality.TACTILE, "touch",
                  "closes the fingers to a reference contact force; sigma = fingertip forces")
ST = Component("searchtrack", Modality.SCHEMA, "SEARCHTRACK", "the SEARCHTRACK schema (p_st)")

_ST_COMPOSITE = SchemaAction(("saccade", "track")).name
_RT_COMPOSITE = SchemaAction(("reach", "touch")).name

SEARCHTRACK = SchemaSpec(
    name="SEARCHTRACK",
    description="moves the pan/tilt head in search of a colour feature, then tracks it",
    components=(SACCADE, TRACK),
    actions=(SchemaAction(("saccade",)), SchemaAction(("track",)), SchemaAction(("saccade", "track"))),
    rules=(
        OutcomeRule("?1", Outcome.SUCCESS, "c_track quiesces: MMI reward"),
    ),
    stimulus="track",
    reference_policy={"XX": _ST_COMPOSITE, "0-": _ST_COMPOSITE, "00": _ST_COMPOSITE},
    reference_transitions=(
        ("XX", _ST_COMPOSITE, "0-"),
        ("XX", _ST_COMPOSITE, "00"),
        ("0-", _ST_COMPOSITE, "0-"),
        ("0-", _ST_COMPOSITE, "00"),
        ("00", _ST_COMPOSITE, "01"),
    ),
    time_limit=20.0,
)

REACHTOUCH = SchemaSpec(
    name="REACHTOUCH",
    description="seeks out a colour feature with SEARCHTRACK, then reaches out and touches it",
    components=(ST, REACH, TOUCH),
    actions=(SchemaAction(("searchtrack",)), SchemaAction(("reach",)), SchemaAction(("touch",)),
             SchemaAction(("reach", "touch"))),
    rules=(
        OutcomeRule("??1", Outcome.SUCCESS, "c_touch quiesces: MMI reward"),
        OutcomeRule("-??", Outcome.UNDEFINED, "SEARCHTRACK found no stimulus"),
        OutcomeRule("?1-", Outcome.FAILURE, "c_reach quiesces without contact: out of reach"),
    ),
    stimulus="reach",
    reference_policy={"XXX": _RT_COMPOSITE, "X--": "searchtrack",
                      "1XX": _RT_COMPOSITE, "X0-": _RT_COMPOSITE, "X00": _RT_COMPOSITE},
    reference_transitions=(
        ("XXX", _RT_COMPOSITE, "X0-"),
        ("XXX", _RT_COMPOSITE, "X--"),
        ("X--", "searchtrack", "1XX"),
        ("X--", "searchtrack", "-XX"),
        ("1XX", _RT_COMPOSITE, "X0-"),
        ("X0-", _RT_COMPOSITE, "X00"),
        ("X0-", _RT_COMPOSITE, "X1-"),
        ("X00", _RT_COMPOSITE, "X01"),
    ),
    time_limit=40.0,
)

SCHEMAS: dict[str, SchemaSpec] = {s.name: s for s in (SEARCHTRACK, REACHTOUCH)}


def get_schema(name: str) -> SchemaSpec:
    """Looks up a schema by name, case-insensitively ("searchtrack" works)."""
    try:
        return SCHEMAS[name.strip().upper()]
    except KeyError:
        raise KeyError(f"unknown schema {name!r}; known: {', '.join(SCHEMAS)}") from None


def policy_agreement(spec: SchemaSpec, policy: Mapping[str, str]) -> dict[str, bool]:
    """Per Fig. 2 state: does `policy` pick Fig. 2's action? (missing state: False)."""
    return {s: policy.get(s) == a for s, a in spec.reference_policy.items()}


def matches_reference(spec: SchemaSpec, policy: Mapping[str, str]) -> bool:
    """True when `policy` picks Fig. 2's action in every Fig. 2 state."""
    return all(policy_agreement(spec, policy).values())


# ---------------------------------------------------------------------------
# Resource binding for REACHTOUCH: which arm can reach the target.

def bind_arm(target: Sequence[float], shoulders: Mapping[str, Sequence[float]],
             reach_radius: float) -> tuple[str, bool]:
    """Chooses the arm that can reach `target` (paper, Sec. III and [8]).

    Args:
        target: the triangulated target x, world frame, m.
        shoulders: arm name -> shoulder centre, world frame, m.
        reach_radius: how far from its shoulder an arm can put its palm, m.

    Returns:
        (arm, reachable): the arm whose shoulder is nearest the target, and
        whether the target lies within `reach_radius` of it. An unreachable
        target still binds the nearest arm, so the schema runs and fails
        (reach quiesces without contact), as in the paper's out-of-reach case.

    Raises:
        ValueError: on a non-finite target or no shoulders.
    """
    x = np.asarray(target, dtype=float)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        raise ValueError(f"target must be 3 finite numbers, got {target}")
    if not shoulders:
        raise ValueError("no arms to bind")
    distances = {arm: float(np.linalg.norm(x - np.asarray(p, float))) for arm, p in shoulders.items()}
    arm = min(sorted(distances), key=lambda a: distances[a])
    return arm, distances[arm] <= reach_radius
