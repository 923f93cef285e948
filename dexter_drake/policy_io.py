"""Learned schema policies as JSON: states, actions, Q values, seed and versions.

A policy file is what `dexter-drake learn-schema` writes and what
`dexter-drake run-schema` and `dexter-drake graph schema` read. It holds the
learner (Q values and visit counts per predicate state), its greedy policy,
whether that policy is Fig. 2's, how it was learned (mode, seed, episodes,
parameters, learning curve, observed transitions) and the versions of the
software that learned it. Writing is atomic; reading checks every field and
raises `ConfigError(file, field, reason)` on a corrupt or mismatched file.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import math
import platform
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from dexter_drake.atomic_io import write_json
from dexter_drake.bounded_parse import parse_json
from dexter_drake.colours import COLOURS
from dexter_drake.errors import ConfigError, read_input_text
from dexter_drake.qlearning import QTable
from dexter_drake.schema import SCHEMAS, SchemaSpec, check_state_key, matches_reference
from dexter_drake.schema_learning import Learner, LearningParams

FORMAT = "dexter-drake/schema-policy"
FORMAT_VERSION = 1
MODES = ("robot", "recorded", "model")
#: Largest magnitude of a Q value, visit count or curve point in a policy file (MMI returns
#: are at most 1; counts of a long learning run are far below this).
VALUE_LIMIT = 1e12


@dataclasses.dataclass
class SchemaPolicy:
    """A learned schema policy and how it was obtained.

    Attributes:
        spec: the schema.
        learner: Q values and visit counts.
        colour: the colour class the schema was learned with (its sigma).
        seed: the seed of every random draw of the learning run.
        episodes: number of learning episodes.
        mode: "robot" (the simulated station), "recorded" (Q-learning on
            transitions recorded on the robot) or "model" (a predicate-level
            model given in code, e.g. a test double).
        params: the learning parameters.
        curve: MMI reward per episode.
        transitions: observed transitions under the greedy policy
            (`schema_learning.greedy_transition_counts` rows).
        recorded: the transition model learned on (mode "recorded"), rows of
            `TransitionModel.to_json`, else empty.
        versions: package versions at learning time.
        scenario: the scenario learned in, if any.
    """

    spec: SchemaSpec
    learner: Learner
    colour: str
    seed: int
    episodes: int
    mode: str
    params: LearningParams = dataclasses.field(default_factory=LearningParams)
    curve: list[float] = dataclasses.field(default_factory=list)
    transitions: list[dict] = dataclasses.field(default_factory=list)
    recorded: list[dict] = dataclasses.field(default_factory=list)
    versions: dict[str, str] = dataclasses.field(default_factory=dict)
    scenario: str = ""

    @property
    def greedy(self) -> dict[str, str]:
        return self.learner.policy(self.spec)

    @property
    def matches_fig2(self) -> bool:
        return matches_reference(self.spec, self.greedy)


def versions() -> dict[str, str]:
    """Versions of the software that matters for reproducing a learning run."""
    out = {"python": platform.python_version()}
    for dist, key in (("dexter-drake", "dexter_drake"), ("drake", "drake"), ("numpy", "numpy")):
        try:
            out[key] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[key] = "unknown"
    return out


def policy_to_json(policy: SchemaPolicy) -> dict[str, Any]:
    """The JSON document of a policy (plain types, finite numbers only)."""
    spec = policy.spec
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "schema": spec.name,
        "colour": policy.colour,
        "components": list(spec.component_names),
        "actions": list(spec.action_names),
        "initial_q": float(policy.learner.q.initial),
        "q": {k: [float(x) for x in v] for k, v in sorted(policy.learner.q.values.items())},
        "visits": {k: [int(x) for x in v] for k, v in sorted(policy.learner.visits.items())},
        "greedy": policy.greedy,
        "matches_fig2": policy.matches_fig2,
        "seed": int(policy.seed),
        "episodes": int(policy.episodes),
        "mode": policy.mode,
        "scenario": policy.scenario,
        "learning": dataclasses.asdict(policy.params),
        "learning_curve": [float(x) for x in policy.curve],
        "transitions": policy.transitions,
        "recorded_transitions": policy.recorded,
        "versions": dict(policy.versions or versions()),
    }


def save_policy(path: str | Path, policy: SchemaPolicy) -> None:
    """Writes a policy file atomically."""
    write_json(path, policy_to_json(policy))


def _finite_row(row: Any, n: int, file: str, field: str, *, nonnegative: bool = False) -> np.ndarray:
    if not isinstance(row, list) or len(row) != n:
        raise ConfigError(file, field, f"must be a list of {n} numbers (one per action)")
    out = []
    for x in row:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or abs(x) > VALUE_LIMIT:
            raise ConfigError(file, field, f"must hold finite numbers of magnitude <= {VALUE_LIMIT:g}, "
                                           f"got {str(x)[:40]}")
        if nonnegative and x < 0:
            raise ConfigError(file, field, f"must be >= 0, got {x!r}")
        out.append(float(x))
    return np.asarray(out)


def _check_transitions(rows: list, spec: SchemaSpec, file: str, key: str, counts: tuple[str, ...],
                       durations: tuple[str, ...]) -> None:
    """Each row names the schema's action and two of its state keys, with an integer
    count >= 1 and finite durations >= 0 (s) where the row kind has them."""
    for i, row in enumerate(rows):
        at = f"{key}[{i}]"
        if not isinstance(row, dict) or not isinstance(row.get("action"), str) \
                or row["action"] not in spec.action_names:
            raise ConfigError(file, at, f"must name one of the schema's actions {list(spec.action_names)}")
        for k in ("state", "next_state"):
            if not isinstance(row.get(k), str):
                raise ConfigError(file, f"{at}.{k}", "must be a state key string")
            try:
                check_state_key(row[k], len(spec.components))
            except ValueError as e:
                raise ConfigError(file, f"{at}.{k}", str(e)) from None
        for k in counts:
            c = row.get(k)
            if isinstance(c, bool) or not isinstance(c, int) or not 1 <= c <= 10 ** 12:
                raise ConfigError(file, f"{at}.{k}", f"must be an integer in [1, 10^12], got {c!r}")
        for k in durations:
            d = row.get(k)
            if isinstance(d, bool) or not isinstance(d, (int, float)) or not (math.isfinite(d) and 0 <= d <= 1e6):
                raise ConfigError(file, f"{at}.{k}", f"must be a finite duration in [0, 10^6] s, got {d!r}")


def policy_from_json(data: Any, file: str = "<policy>", expect_schema: str | None = None) -> SchemaPolicy:
    """Checks a policy document and builds the policy; ConfigError on any problem."""
    if not isinstance(data, dict):
        raise ConfigError(file, "", "a policy file must hold a JSON object")

    def need(key: str, kind, what: str):
        if key not in data:
            raise ConfigError(file, key, "missing")
        value = data[key]
        if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
            raise ConfigError(file, key, f"must be {what}, got {type(value).__name__}")
        return value

    if need("format", str, "a string") != FORMAT:
        raise ConfigError(file, "format", f"expected {FORMAT!r}, got {data['format']!r}")
    version = need("format_version", int, "an integer")
    if version != FORMAT_VERSION:
        raise ConfigError(file, "format_version", f"this version reads {FORMAT_VERSION}, got {version}")
    name = need("schema", str, "a string")
    if name not in SCHEMAS:
        raise ConfigError(file, "schema", f"unknown schema {name!r}; known: {', '.join(SCHEMAS)}")
    if expect_schema is not None and name != expect_schema.upper():
        raise ConfigError(file, "schema", f"is a {name} policy, a {expect_schema.upper()} policy was asked for")
    spec = SCHEMAS[name]
    colour = need("colour", str, "a string")
    if colour not in COLOURS:
        raise ConfigError(file, "colour", f"unknown colour {colour!r}; known: {', '.join(sorted(COLOURS))}")
    if need("components", list, "a list") != list(spec.component_names):
        raise ConfigError(file, "components", f"{data['components']} does not match {name}'s state "
                                              f"{list(spec.component_names)}")
    if need("actions", list, "a list") != list(spec.action_names):
        raise ConfigError(file, "actions", f"{data['actions']} does not match {name}'s actions "
                                           f"{list(spec.action_names)}")
    n = len(spec.actions)
    initial = need("initial_q", (int, float), "a number")
    if not math.isfinite(initial) or abs(initial) > VALUE_LIMIT:
        raise ConfigError(file, "initial_q", f"must be finite, of magnitude <= {VALUE_LIMIT:g}")

    def table(key: str, nonnegative: bool) -> dict[str, np.ndarray]:
        rows = need(key, dict, "an object of state -> list")
        out = {}
        for state, row in rows.items():
            try:
                check_state_key(state, len(spec.components))
            except ValueError as e:
                raise ConfigError(file, f"{key}.{state}", str(e)) from None
            out[state] = _finite_row(row, n, file, f"{key}.{state}", nonnegative=nonnegative)
        return out

    q_values = table("q", False)
    visits = table("visits", True)
    for state in visits:
        if state not in q_values:
            raise ConfigError(file, f"visits.{state}", "has no Q row")
    learner = Learner(QTable(spec.action_names, q_values, float(initial)), visits)
    greedy = need("greedy", dict, "an object of state -> action")
    expected = learner.policy(spec)
    for state, action in greedy.items():
        if expected.get(state) != action:
            raise ConfigError(file, f"greedy.{state}",
                              f"says {action!r} but the Q values give {expected.get(state)!r}")
    seed = need("seed", int, "an integer")
    if not 0 <= seed < 2 ** 63:
        raise ConfigError(file, "seed", "must be in [0, 2^63)")
    episodes = need("episodes", int, "an integer")
    if not 0 <= episodes <= 10 ** 9:
        raise ConfigError(file, "episodes", f"must be in [0, 10^9], got {episodes}")
    mode = need("mode", str, "a string")
    if mode not in MODES:
        raise ConfigError(file, "mode", f"unknown mode {mode!r}; known: {', '.join(MODES)}")
    learning = need("learning", dict, "an object")
    fields = {f.name for f in dataclasses.fields(LearningParams)}
    for key, value in learning.items():
        if key not in fields:
            raise ConfigError(file, f"learning.{key}", "unknown parameter")
        if isinstance(value, bool) or not (isinstance(value, (int, float)) or value is None and key == "time_limit"):
            raise ConfigError(file, f"learning.{key}", f"must be a number, got {type(value).__name__}")
    try:
        params = LearningParams(**learning)
    except (TypeError, ValueError) as e:
        bad = next((k for k in learning if k in str(e)), "")
        raise ConfigError(file, f"learning.{bad}" if bad else "learning", str(e)) from None
    curve_raw = need("learning_curve", list, "a list")
    curve = list(_finite_row(curve_raw, len(curve_raw), file, "learning_curve")) if curve_raw else []
    transitions = need("transitions", list, "a list")
    _check_transitions(transitions, spec, file, "transitions", ("count",), ())
    recorded = data.get("recorded_transitions", [])
    if not isinstance(recorded, list):
        raise ConfigError(file, "recorded_transitions", "must be a list")
    _check_transitions(recorded, spec, file, "recorded_transitions", ("count",), ("duration",))
    found_versions = need("versions", dict, "an object")
    return SchemaPolicy(spec=spec, learner=learner, colour=colour, seed=seed, episodes=episodes,
                        mode=mode, params=params, curve=[float(c) for c in curve],
                        transitions=transitions, recorded=recorded,
                        versions={str(k): str(v) for k, v in found_versions.items()},
                        scenario=str(data.get("scenario", "")))


def load_policy(path: str | Path, expect_schema: str | None = None) -> SchemaPolicy:
    """Reads and checks a policy file; ConfigError naming the file and field on any problem."""
    file = str(path)
    return policy_from_json(parse_json(read_input_text(path), file), file, expect_schema)


def shipped_policy_path(schema: str) -> Path:
    """Where the learned policy of `schema` ships: models/policies/<schema>.json."""
    name = schema.strip().lower()
    return Path(str(resources.files("dexter_drake.models").joinpath("policies", f"{name}.json")))


def load_shipped_policy(schema: str) -> SchemaPolicy:
    """The shipped learned policy of `schema` (ConfigError if missing or corrupt)."""
    return load_policy(shipped_policy_path(schema), expect_schema=schema)
