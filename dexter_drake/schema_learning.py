"""Learning a schema with the multi-modal imperative: tabular Q-learning over predicate states.

One decision machine, `schema_step`, runs a schema. It is a pure function of
(Q table, run state, observed predicate state, time), so the same code runs
inside the schema-policy LeafSystem's unrestricted update event (the
Q table and the run state live in Drake abstract state: a Context is the whole
truth) and in the offline loop `learn_on_model` below.

Semantics (a semi-Markov decision process over predicate states):

* A decision happens at the start of an execution, whenever the predicate
  state changes, and when the running action is idle (none of the components
  it runs is transient) and the state has not changed for `dwell_timeout`
  seconds, so that an action that achieves nothing can be abandoned. A busy
  action (something it runs is converging) is given until the state changes.
* A signal lost for a moment is not an event: when the only change is that
  controllers defined at the last decision now read "-" (a fingertip contact
  broken, a blob dropped for a frame), the decision waits until the loss has
  lasted `signal_loss_hold` seconds, and none happens if the signal returns.
  A termination rule that such a loss matches (REACHTOUCH's failure) waits too.
* The reward of a decision step is the MMI reward of the state change
  (`dexter_drake.mmi.mmi_reward`); the discount applies per decision.
* An execution ends when a termination rule of the schema matches (success,
  failure, undefined), or at the time limit: then FAILURE if the schema's
  stimulus was ever seen in this execution, else UNDEFINED. The time limit
  truncates: the last backup bootstraps from the state reached.
* Selecting the action that is already running continues it (controllers are
  not restarted; a running sub-schema keeps its execution).

All randomness is `rng_stream(seed, episode, decision, purpose)`: an episode
replays bit for bit, in a Simulator or offline.

Two learning modes exist. `robot` (the default of `dexter-drake learn-schema`)
simulates the full station with the real controllers and predicates, the
update in Drake events (`dexter_drake.diagrams.schema`). `recorded` is a faster,
explicitly named mode: Q-learning on a `RecordedTransitions` model, the
empirical distribution of predicate transitions recorded from robot runs
(`TransitionModel.from_transitions`), driven by the same `schema_step`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Iterable, Protocol, Sequence

import numpy as np

from dexter_drake.mmi import mmi_reward
from dexter_drake.predicate import Predicate
from dexter_drake.qlearning import (QTable, epsilon_greedy, pack_qtable, predicate_state_keys,
                                    qtable_blocks, rng_stream, state_count, state_index,
                                    state_of_index, unpack_qtable)
from dexter_drake.schema import (OUTCOME_CODES, Outcome, SchemaSpec, check_state_key,
                                 outcome_from_code, schema_predicate)
from dexter_drake.state_layout import StateLayout, pack_rows, row_blocks, unpack_rows

#: rng_stream purposes.
PURPOSE_ACTION = 1
PURPOSE_WORLD = 2
PURPOSE_START = 3

#: Sub-schema executions started by a parent get episode numbers
#: parent_episode * SUB_EPISODE_STRIDE + invocation, so they are distinct and seeded.
SUB_EPISODE_STRIDE = 1000


@dataclasses.dataclass(frozen=True)
class LearningParams:
    """Parameters of schema learning and execution.

    Attributes:
        learning_rate: the floor of the Q-learning step size alpha (the paper
            gives none); see `Learner.update`.
        learning_rate_exponent: omega of the step size n^-omega, in (0.5, 1].
        discount: per-decision discount gamma; < 1 makes shorter programs
            preferable, which is what orders the Fig. 2 actions.
        epsilon: epsilon-greedy exploration while learning.
        dwell_timeout: s without a predicate change before a new decision.
        signal_loss_hold: s a controller that was defined must read "-"
            before that loss alone is a decision (0: at once).
        time_limit: s of one execution; None uses the schema's default.
        initial_q: Q value of unvisited (state, action) pairs: 1, the largest
            return of an MMI schema, is optimistic and makes the learner try
            every action of a state before settling.
    """

    learning_rate: float = 0.02
    learning_rate_exponent: float = 0.6
    discount: float = 0.7
    epsilon: float = 0.2
    dwell_timeout: float = 2.0
    signal_loss_hold: float = 0.5
    time_limit: float | None = None
    initial_q: float = 1.0

    def __post_init__(self):
        checks = {
            "learning_rate": 0.0 < self.learning_rate <= 1.0,
            "learning_rate_exponent": 0.5 < self.learning_rate_exponent <= 1.0,
            "discount": 0.0 <= self.discount < 1.0,
            "epsilon": 0.0 <= self.epsilon <= 1.0,
            "dwell_timeout": self.dwell_timeout > 0.0 and math.isfinite(self.dwell_timeout),
            "signal_loss_hold": 0.0 <= self.signal_loss_hold < self.dwell_timeout,
            "time_limit": self.time_limit is None or (self.time_limit > 0.0 and math.isfinite(self.time_limit)),
            "initial_q": math.isfinite(self.initial_q),
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"LearningParams.{name} is out of range: {getattr(self, name)}")

    def limit(self, spec: SchemaSpec) -> float:
        return spec.time_limit if self.time_limit is None else self.time_limit


@dataclasses.dataclass(frozen=True)
class Transition:
    """One decision step of an execution, as recorded for learning curves, graphs and models.

    Attributes:
        episode, decision: where it happened (decision counts from 1).
        state, action: the state decided in and the action index taken.
        next_state: the state at the next decision.
        reward: the MMI reward of the change.
        duration: s between the two decisions.
        outcome: the outcome if the execution ended here, else None.
    """

    episode: int
    decision: int
    state: str
    action: int
    next_state: str
    reward: float
    duration: float
    outcome: Outcome | None


@dataclasses.dataclass(frozen=True)
class RunState:
    """Where one schema execution is (kept in Drake abstract state by the LeafSystem).

    Attributes:
        episode: number of the current/last execution (0: never started).
        running: an execution is in progress.
        outcome: how the last execution ended (None while running/never).
        decision: decisions taken in this execution.
        key: the state at the last decision ("" before the first).
        action: action index running (-1: none).
        decided_at, started_at, ended_at: simulated times, s.
        mmi_reward: MMI reward collected in this execution.
        stimulus_seen: the schema's stimulus component was defined (0 or 1)
            at some point of this execution.
        invocation: number of sub-schema invocations in this execution.
        lost_since: simulated time since which the state has differed from
            the last decision's only by signals lost (None: it has not).
        commands: per component, 0 = not running, 1 = running (primitive), or
            the episode number given to a running sub-schema.
        last: the decision step completed at the last observation, or None.
        history: every decision step of this execution, in order.
    """

    episode: int = 0
    running: bool = False
    outcome: Outcome | None = None
    decision: int = 0
    key: str = ""
    action: int = -1
    decided_at: float = 0.0
    started_at: float = 0.0
    ended_at: float = 0.0
    mmi_reward: float = 0.0
    stimulus_seen: bool = False
    invocation: int = 0
    lost_since: float | None = None
    commands: tuple[float, ...] = ()
    last: Transition | None = None
    history: tuple[Transition, ...] = ()

    @property
    def predicate(self) -> Predicate:
        """The schema's own predicate X/-/0/1."""
        return schema_predicate(self.running, self.outcome)


@dataclasses.dataclass
class Learner:
    """A schema's learned values: the Q table and per-(state, action) visit counts.

    The step size of the n-th backup of (s, a) is max(learning_rate, n^-omega)
    with omega = `learning_rate_exponent`, a polynomial schedule (Even-Dar and
    Mansour 2003) that averages out the stochastic predicate transitions (is
    the stimulus in view, is it within reach) yet forgets the optimistic
    initial values faster than the plain sample average 1/n.

    Attributes:
        q: the Q table (`dexter_drake.qlearning.QTable`).
        visits: state -> visits per action.
    """

    q: QTable
    visits: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    def update(self, state: str, action: int, reward: float, next_state: str | None,
               params: "LearningParams") -> float:
        """One Q-learning backup; returns the TD error."""
        row = self.visits.setdefault(state, np.zeros(len(self.q.actions)))
        row[action] += 1.0
        alpha = max(params.learning_rate, row[action] ** -params.learning_rate_exponent)
        return self.q.update(state, action, reward, next_state, alpha, params.discount)

    def greedy(self, state: str) -> int:
        """The best action among those tried in `state` (all, if none was tried).

        Untried actions keep the initial (optimistic) value, which says nothing
        about them; they are left out so the policy reflects experience.
        """
        visits = self.visits.get(state)
        allowed = None if visits is None or not np.any(visits > 0) else visits > 0
        return self.q.greedy(state, allowed)

    def policy(self, spec: SchemaSpec) -> dict[str, str]:
        """The greedy action name in every state with a Q row."""
        return {s: spec.actions[self.greedy(s)].name for s in sorted(self.q.values)}

    def copy(self) -> "Learner":
        return Learner(self.q.copy(), {k: v.copy() for k, v in self.visits.items()})


def new_learner(spec: SchemaSpec, params: "LearningParams | None" = None) -> Learner:
    """An empty learner over the schema's actions."""
    params = params or LearningParams()
    return Learner(QTable(spec.action_names, initial=params.initial_q))


def idle_state(spec: SchemaSpec) -> RunState:
    """A schema that has never run: predicate X, nothing commanded."""
    return RunState(commands=(0.0,) * len(spec.components))


def start_execution(spec: SchemaSpec, episode: int, t: float) -> RunState:
    """A fresh execution numbered `episode` (> 0) starting at time `t` (s)."""
    if episode <= 0:
        raise ValueError(f"episode numbers are positive, got {episode}")
    return RunState(episode=int(episode), running=True, started_at=float(t), decided_at=float(t),
                    commands=(0.0,) * len(spec.components))


def stop_execution(spec: SchemaSpec, run: RunState, t: float) -> RunState:
    """Stops the execution (the parent chose another action): predicate X, nothing commanded."""
    return dataclasses.replace(run, running=False, outcome=None, action=-1, ended_at=float(t),
                               commands=(0.0,) * len(spec.components), last=None)


def choose_action(spec: SchemaSpec, learner: Learner, key: str, *, explore: bool, epsilon: float,
                  seed: int, episode: int, decision: int, current: int = -1) -> int:
    """Epsilon-greedy on Q when exploring (ties at random), else `Learner.greedy`.

    Executing (not exploring) in a state the learner never tried anything in,
    the running action `current` continues: there is no experience to change it.
    """
    if not explore:
        if current >= 0 and not np.any(learner.visits.get(key, 0.0)):
            return current
        return learner.greedy(key)
    rng = rng_stream(seed, episode, decision, PURPOSE_ACTION)
    return epsilon_greedy(learner.q.q(key), epsilon, rng)


def _commands(spec: SchemaSpec, run: RunState, action: int) -> tuple[tuple[float, ...], int]:
    """Component commands for running `action` after `run.action`; returns (commands, invocation)."""
    mask = spec.running_mask(action)
    previous = run.commands if len(run.commands) == len(mask) else (0.0,) * len(mask)
    still = spec.running_mask(run.action) if run.action >= 0 else np.zeros(len(mask), bool)
    invocation = run.invocation
    out = []
    for i, c in enumerate(spec.components):
        if not mask[i]:
            out.append(0.0)
        elif not c.is_schema:
            out.append(1.0)
        elif still[i] and previous[i] > 0:
            out.append(previous[i])  # continue the running sub-schema execution
        else:
            invocation += 1
            out.append(float(run.episode * SUB_EPISODE_STRIDE + invocation))
    return tuple(out), invocation


def busy(spec: SchemaSpec, key: str, action: int) -> bool:
    """Is the running action still doing something: is any component it runs transient (0)?

    A busy action is left alone until the predicate state changes; an idle one
    (every component it runs at X, - or 1) is re-decided after the dwell timeout.
    """
    if action < 0:
        return False
    mask = spec.running_mask(action)
    return any(m and s == Predicate.TRANSIENT.symbol for m, s in zip(mask, key))


def only_signal_lost(spec: SchemaSpec, before: str, after: str) -> bool:
    """Do `before` and `after` differ only by controllers that were defined (0 or 1) and read "-"?

    Sub-schemas are left out: their "-" is an outcome, not a dropped signal.
    """
    defined = (Predicate.TRANSIENT.symbol, Predicate.QUIESCENT.symbol)
    lost = False
    for c, b, a in zip(spec.components, before, after):
        if b == a:
            continue
        if c.is_schema or b not in defined or a != Predicate.UNDEFINED.symbol:
            return False
        lost = True
    return lost


def settling(spec: SchemaSpec, key: str, action: int) -> bool:
    """Is the running action still starting up, or running a sub-schema as an option?

    True when a component the action runs still reads X (its controller has not
    produced a predicate yet: states seen then are artefacts of update order),
    or "-" although its sigma is always measured (`Component.always_defined`:
    the saccade before it has chosen its first target), or a sub-schema it runs
    reads 0: a sub-schema is a temporally extended
    action, invoked "until such a feature is found and tracked" (Fig. 2), so
    its parent does not decide while it runs.
    """
    if action < 0:
        return False
    mask = spec.running_mask(action)
    for i, c in enumerate(spec.components):
        if mask[i] and (key[i] == Predicate.UNKNOWN.symbol
                        or (c.always_defined and key[i] == Predicate.UNDEFINED.symbol)
                        or (c.is_schema and key[i] == Predicate.TRANSIENT.symbol)):
            return True
    return False


def schema_step(spec: SchemaSpec, learner: Learner, run: RunState, key: str, t: float,
                params: LearningParams, *, learn: bool, explore: bool, seed: int) -> RunState:
    """Advances a schema execution by one observation of its predicate state.

    Args:
        spec: the schema.
        learner: its Q table and visit counts; updated in place when `learn`
            and a decision step completes.
        run: the execution's state before this observation.
        key: the predicate state observed now, e.g. "0-".
        t: simulated time now, s.
        params: learning/execution parameters.
        learn: apply the Q-learning backup at decisions.
        explore: choose epsilon-greedily (else greedily).
        seed: the seed of all random draws.

    Returns:
        The new run state. `run.last` is the decision step completed at this
        observation (None if no decision happened).
    """
    check_state_key(key, len(spec.components))
    if not run.running:
        return run if run.last is None else dataclasses.replace(run, last=None)
    stim = spec.component_index(spec.stimulus)
    seen = run.stimulus_seen or key[stim] in (Predicate.TRANSIENT.symbol, Predicate.QUIESCENT.symbol)
    if run.action < 0:
        action = choose_action(spec, learner, key, explore=explore, epsilon=params.epsilon, seed=seed,
                               episode=run.episode, decision=1)
        commands, invocation = _commands(spec, run, action)
        return dataclasses.replace(run, decision=1, key=key, action=action, decided_at=float(t),
                                   stimulus_seen=seen, commands=commands, invocation=invocation,
                                   last=None)
    changed = key != run.key
    over_time = t - run.started_at >= params.limit(spec) - 1e-12
    stalled = not busy(spec, key, run.action) and t - run.decided_at >= params.dwell_timeout - 1e-12
    if settling(spec, key, run.action) and not over_time:
        changed = stalled = False  # the action is starting up, or a sub-schema (an option) runs
    lost_since = None
    if changed and params.signal_loss_hold > 0.0 and only_signal_lost(spec, run.key, key):
        lost_since = float(t) if run.lost_since is None else run.lost_since
        if t - lost_since < params.signal_loss_hold - 1e-12:
            changed = False  # a momentary loss (contact chatter): wait for it to last
    if not changed and not stalled and not over_time:
        if seen != run.stimulus_seen or run.last is not None or lost_since != run.lost_since:
            return dataclasses.replace(run, stimulus_seen=seen, last=None, lost_since=lost_since)
        return run

    reward = mmi_reward(spec, run.key, key)
    rule = spec.outcome(key)
    outcome = rule.outcome if rule is not None else None
    if reward > 0.0 and outcome is None:
        outcome = Outcome.SUCCESS  # the schema's rewarding event always ends it
    truncated = outcome is None and over_time
    if truncated:
        outcome = Outcome.FAILURE if seen else Outcome.UNDEFINED
    if learn:
        terminal = outcome is not None and not truncated
        learner.update(run.key, run.action, reward, None if terminal else key, params)
    step = Transition(run.episode, run.decision, run.key, run.action, key, reward,
                      float(t - run.decided_at), outcome)
    total = run.mmi_reward + reward
    if outcome is not None:
        return dataclasses.replace(run, running=False, outcome=outcome, key=key, action=-1,
                                   ended_at=float(t), mmi_reward=total, stimulus_seen=seen, lost_since=None,
                                   commands=(0.0,) * len(spec.components), last=step,
                                   history=run.history + (step,))
    decision = run.decision + 1
    action = choose_action(spec, learner, key, explore=explore, epsilon=params.epsilon, seed=seed,
                           episode=run.episode, decision=decision, current=run.action)
    commands, invocation = _commands(spec, run, action)
    return dataclasses.replace(run, decision=decision, key=key, action=action, decided_at=float(t),
                               mmi_reward=total, stimulus_seen=seen, commands=commands, lost_since=None,
                               invocation=invocation, last=step, history=run.history + (step,))


# ---------------------------------------------------------------------------
# Offline learning on a predicate-transition model (the `recorded` mode).

class PredicateWorld(Protocol):
    """A predicate-level model of how a schema's state responds to its actions."""

    def reset(self, rng: np.random.Generator) -> None:
        """Starts a new execution (e.g. draws a new placement)."""

    def sample(self, state: str, action: int, rng: np.random.Generator,
               dwell_timeout: float) -> tuple[str, float]:
        """The next different state reached by running `action` from `state`, and the time it
        takes (s); (state, dwell_timeout) if nothing changes within the dwell timeout."""


@dataclasses.dataclass
class TransitionModel:
    """The empirical distribution of predicate transitions recorded on the robot.

    Attributes:
        schema: the schema's name.
        counts: (state, action) -> list of (next_state, mean duration s, count).
    """

    schema: str
    counts: dict[tuple[str, int], list[tuple[str, float, int]]]

    @classmethod
    def from_transitions(cls, spec: SchemaSpec, transitions: Iterable[Transition]) -> "TransitionModel":
        """Builds the model from recorded decision steps (truncations are skipped)."""
        acc: dict[tuple[str, int], dict[str, list[float]]] = {}
        for tr in transitions:
            if tr.outcome is not None and tr.reward == 0.0 and spec.outcome(tr.next_state) is None:
                continue  # a time-limit truncation, not a transition of the system
            acc.setdefault((tr.state, tr.action), {}).setdefault(tr.next_state, []).append(tr.duration)
        counts = {sa: [(nxt, float(np.mean(d)), len(d)) for nxt, d in sorted(by.items())]
                  for sa, by in sorted(acc.items())}
        return cls(spec.name, counts)

    def reset(self, rng: np.random.Generator) -> None:
        del rng  # the recorded model is Markov over predicate states: nothing hidden to draw

    def sample(self, state: str, action: int, rng: np.random.Generator,
               dwell_timeout: float) -> tuple[str, float]:
        """Draws a recorded successor; unrecorded pairs are taken to change nothing."""
        options = self.counts.get((state, action))
        if not options:
            return state, dwell_timeout
        weights = np.array([c for _, _, c in options], float)
        nxt, duration, _ = options[int(rng.choice(len(options), p=weights / weights.sum()))]
        if nxt == state:
            return state, dwell_timeout
        return nxt, min(duration, dwell_timeout) if duration > 0 else 1e-3

    def to_json(self, spec: SchemaSpec) -> list[dict]:
        return [{"state": s, "action": spec.actions[a].name, "next_state": n, "duration": d, "count": c}
                for (s, a), rows in self.counts.items() for n, d, c in rows]

    @classmethod
    def from_json(cls, spec: SchemaSpec, rows: Sequence[dict]) -> "TransitionModel":
        counts: dict[tuple[str, int], list[tuple[str, float, int]]] = {}
        for row in rows:
            sa = (check_state_key(str(row["state"]), len(spec.components)), spec.action_index(row["action"]))
            counts.setdefault(sa, []).append(
                (check_state_key(str(row["next_state"]), len(spec.components)),
                 float(row["duration"]), int(row["count"])))
        return cls(spec.name, counts)


def model_values(spec: SchemaSpec, model: TransitionModel, params: LearningParams | None = None,
                 iterations: int = 500, tol: float = 1e-12) -> dict[str, np.ndarray]:
    """Q values that the recorded transitions imply: value iteration on the model.

    Q(s, a) = sum_s' p(s' | s, a) [r(s, s') + gamma V(s')], with V(s') = 0 when
    s' ends the execution (a rule, or the rewarding event), the same backup as
    `schema_step`'s but with the empirical expectation instead of samples. It
    separates what the robot's data favour from what Q-learning's sampling noise
    leaves. Unrecorded (state, action) pairs are NaN; V is the max over recorded
    actions, and 0 for a state in which no action was recorded.

    Returns:
        state -> Q per action (NaN where unrecorded), for every state with a recorded action.
    """
    params = params or LearningParams()
    states = sorted({s for s, _ in model.counts})
    # Per (state, action): (probability, reward, ends, next state) of each recorded successor.
    outcomes: dict[tuple[str, int], list[tuple[float, float, bool, str]]] = {}
    for (s, a), rows in model.counts.items():
        total = sum(c for _, _, c in rows)
        outcomes[s, a] = []
        for nxt, _, c in rows:
            r = mmi_reward(spec, s, nxt)
            outcomes[s, a].append((c / total, r, r > 0.0 or spec.outcome(nxt) is not None, nxt))
    values = {s: 0.0 for s in states}
    q: dict[str, np.ndarray] = {}
    for _ in range(iterations):
        q = {s: np.full(len(spec.actions), np.nan) for s in states}
        for (s, a), rows in outcomes.items():
            acc = 0.0
            for p, r, end, nxt in rows:
                acc += p * (r + (0.0 if end else params.discount * values.get(nxt, 0.0)))
            q[s][a] = acc
        new = {s: float(np.nanmax(row)) for s, row in q.items()}
        delta = max(abs(new[s] - values[s]) for s in states) if states else 0.0
        values = new
        if delta < tol:
            break
    return q


@dataclasses.dataclass
class LearningResult:
    """What a learning run produced.

    Attributes:
        learner: the learned Q table and visit counts.
        curve: MMI reward collected per episode.
        outcomes: outcome per episode.
        decisions: decision steps per episode.
        transitions: every decision step, in order.
    """

    learner: Learner
    curve: list[float]
    outcomes: list[Outcome]
    decisions: list[int]
    transitions: list[Transition]


def run_on_model(spec: SchemaSpec, world: PredicateWorld, learner: Learner, episode: int, seed: int,
                 params: LearningParams, *, learn: bool, explore: bool,
                 max_decisions: int = 1000) -> tuple[RunState, list[Transition]]:
    """Runs one execution of `spec` against a predicate-level world, with `schema_step`.

    Time advances from one state change to the next as the world says; the
    execution ends as in the robot (rules, time limit).

    Returns:
        The final run state and the decision steps taken, in order.
    """
    history: list[Transition] = []
    world.reset(rng_stream(seed, episode, 0, PURPOSE_START))
    t = 0.0
    run = start_execution(spec, episode, t)
    key = spec.initial_state
    run = schema_step(spec, learner, run, key, t, params, learn=learn, explore=explore, seed=seed)
    for _ in range(max_decisions):
        if not run.running:
            break
        rng = rng_stream(seed, episode, run.decision, PURPOSE_WORLD)
        nxt, dt = world.sample(key, run.action, rng, params.dwell_timeout)
        remaining = params.limit(spec) - (t - run.started_at)
        if dt <= remaining:
            t, key = t + dt, nxt
        else:
            t = run.started_at + params.limit(spec)  # the time limit comes first
        run = schema_step(spec, learner, run, key, t, params, learn=learn, explore=explore, seed=seed)
        if run.last is not None:
            history.append(run.last)
    return run, history


def learn_on_model(spec: SchemaSpec, world: PredicateWorld, episodes: int, seed: int,
                   params: LearningParams | None = None,
                   learner: Learner | None = None) -> LearningResult:
    """Q-learning with the MMI from scratch (or from `q`) against a predicate-level world.

    Episodes are numbered 1..episodes; episode k draws from rng_stream(seed, k, ...).
    """
    params = params or LearningParams()
    learner = learner if learner is not None else new_learner(spec, params)
    curve, outcomes, decisions, transitions = [], [], [], []
    for episode in range(1, episodes + 1):
        run, history = run_on_model(spec, world, learner, episode, seed, params, learn=True, explore=True)
        curve.append(run.mmi_reward)
        outcomes.append(run.outcome if run.outcome is not None else Outcome.FAILURE)
        decisions.append(len(history))
        transitions += history
    return LearningResult(learner, curve, outcomes, decisions, transitions)


def greedy_transition_counts(spec: SchemaSpec, transitions: Iterable[Transition],
                             learner: Learner) -> list[dict]:
    """Observed transitions under the greedy action of each state, with counts (for graphs)."""
    acc: dict[tuple[str, int, str], list] = {}
    for tr in transitions:
        if tr.action != learner.greedy(tr.state):
            continue
        row = acc.setdefault((tr.state, tr.action, tr.next_state), [0, 0.0, None])
        row[0] += 1
        row[1] = max(row[1], tr.reward)
        row[2] = tr.outcome.value if tr.outcome is not None else row[2]
    return [{"state": s, "action": spec.actions[a].name, "next_state": n, "count": c,
             "reward": r, "outcome": o} for (s, a, n), (c, r, o) in sorted(acc.items())]


def plot_learning_curve(curves: dict[str, Sequence[float]], path, title: str = "") -> None:
    """Writes MMI reward per episode (and a 10-episode running mean) as a PNG/SVG, atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexter_drake.atomic_io import atomic_path

    fig, ax = plt.subplots(figsize=(6, 3.2))
    for label, curve in curves.items():
        y = np.asarray(curve, float)
        x = np.arange(1, len(y) + 1)
        line, = ax.plot(x, y, ".", alpha=0.35)
        k = min(10, len(y))
        if k:
            mean = np.convolve(y, np.ones(k) / k, mode="valid")
            ax.plot(np.arange(k, len(y) + 1), mean, color=line.get_color(), label=f"{label} (mean of {k})")
    ax.set_xlabel("episode")
    ax.set_ylabel("MMI reward per episode")
    ax.set_ylim(-0.05, 1.1)
    if title:
        ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def reference_learner(spec: SchemaSpec) -> Learner:
    """Fig. 2's policy written as a Q table (1 for Fig. 2's action, 0 for the others).

    Not learned: for running a schema's wiring before a policy is learned, and as a
    yardstick in tests and benchmarks.
    """
    learner = Learner(QTable(spec.action_names, initial=0.0))
    for state, action in spec.reference_policy.items():
        row = np.zeros(len(spec.actions))
        row[spec.action_index(action)] = 1.0
        learner.q.values[state] = row
        learner.visits[state] = np.ones(len(spec.actions))
    return learner


# ---------------------------------------------------------------------------
# The learner and the execution as numeric state (the SchemaPolicy's discrete
# state groups). Predicate states are indexed as in `qlearning.state_index`.

def learner_layout(spec: SchemaSpec) -> StateLayout:
    """Layout of a `Learner` of `spec`: the Q table (`qlearning.qtable_blocks`:
    q_initial, q_row (4^n), q (4^n, actions)) and the visit counts (visits_row
    (4^n), visits (4^n, actions)), n the schema's components."""
    return _learner_layout(spec.name, len(spec.components), len(spec.actions))


@functools.lru_cache(maxsize=None)
def _learner_layout(name: str, n: int, m: int) -> StateLayout:
    rows = state_count(n)
    return StateLayout(f"{name}Learner", qtable_blocks(rows, m) + row_blocks("visits", rows, m))


def learner_to_vector(learner: Learner, spec: SchemaSpec) -> np.ndarray:
    """`learner` in `learner_layout(spec)`; KeyError on a state that is not one of spec's."""
    layout = learner_layout(spec)
    n = len(spec.components)
    v = layout.zeros()
    pack_qtable(layout, v, learner.q, predicate_state_keys(n))
    visits = {}
    for key, row in learner.visits.items():
        check_state_key(key, n)
        visits[state_index(key)] = row
    pack_rows(layout, v, "visits", visits)
    return v


def learner_from_vector(vector, spec: SchemaSpec) -> Learner:
    """Inverse of `learner_to_vector` (the same numbers, bit for bit)."""
    layout = learner_layout(spec)
    v = layout.check(vector)
    n = len(spec.components)
    visits = {state_of_index(i, n): row for i, row in unpack_rows(layout, v, "visits").items()}
    return Learner(unpack_qtable(layout, v, spec.action_names, predicate_state_keys(n)), visits)


def _transition_blocks(n: int) -> tuple:
    return (("last_defined", ()), ("last_episode", ()), ("last_decision", ()), ("last_state", (n,)),
            ("last_action", ()), ("last_next_state", (n,)), ("last_reward", ()), ("last_duration", ()),
            ("last_outcome", ()))


def run_layout(spec: SchemaSpec) -> StateLayout:
    """Layout of a `RunState` of `spec` without its `history` (a variable-length log).

    Blocks: episode, running (0/1), outcome (`schema.OUTCOME_CODES`, 0: none),
    decision, key_defined (0: no decision yet), key (n predicate values),
    action, decided_at, started_at, ended_at (s), mmi_reward, stimulus_seen
    (0/1), invocation, lost_defined (0/1), lost_since (s), commands (n), and
    the last decision step: last_defined, last_episode, last_decision,
    last_state (n), last_action, last_next_state (n), last_reward,
    last_duration (s), last_outcome (code).
    """
    return _run_layout(spec.name, len(spec.components))


@functools.lru_cache(maxsize=None)
def _run_layout(name: str, n: int) -> StateLayout:
    return StateLayout(f"{name}Execution", (
        ("episode", ()), ("running", ()), ("outcome", ()), ("decision", ()), ("key_defined", ()),
        ("key", (n,)), ("action", ()), ("decided_at", ()), ("started_at", ()), ("ended_at", ()),
        ("mmi_reward", ()), ("stimulus_seen", ()), ("invocation", ()), ("lost_defined", ()),
        ("lost_since", ()), ("commands", (n,))) + _transition_blocks(n))


_SYMBOL_OF_VALUE = {float(p): p.symbol for p in Predicate}


def _key_values(key: str) -> list[float]:
    return [float(Predicate.from_symbol(s)) for s in key]


def _key(values: list[float], start: int, n: int) -> str:
    """The state key of n predicate values stored from `start` (exact small integers)."""
    return "".join(_SYMBOL_OF_VALUE[x] for x in values[start:start + n])


def run_to_vector(run: RunState, spec: SchemaSpec) -> np.ndarray:
    """`run` in `run_layout(spec)` (its history is left out)."""
    layout = run_layout(spec)
    n = len(spec.components)
    v = layout.zeros()
    for block in ("episode", "decision", "action", "decided_at", "started_at", "ended_at",
                  "mmi_reward", "invocation"):
        layout.set(v, block, getattr(run, block))
    layout.set(v, "running", float(run.running))
    layout.set(v, "outcome", OUTCOME_CODES[run.outcome])
    layout.set(v, "stimulus_seen", float(run.stimulus_seen))
    if run.key:
        layout.set(v, "key_defined", 1.0)
        layout.set(v, "key", _key_values(check_state_key(run.key, n)))
    if run.lost_since is not None:
        layout.set(v, "lost_defined", 1.0)
        layout.set(v, "lost_since", run.lost_since)
    layout.set(v, "commands", run.commands if len(run.commands) == n else np.zeros(n))
    step = run.last
    if step is not None:
        for block, value in (("last_defined", 1.0), ("last_episode", step.episode),
                             ("last_decision", step.decision), ("last_state", _key_values(step.state)),
                             ("last_action", step.action), ("last_next_state", _key_values(step.next_state)),
                             ("last_reward", step.reward), ("last_duration", step.duration),
                             ("last_outcome", OUTCOME_CODES[step.outcome])):
            layout.set(v, block, value)
    return v


def run_from_vector(vector, spec: SchemaSpec, history: tuple[Transition, ...] = ()) -> RunState:
    """Inverse of `run_to_vector`, with the execution's `history` given apart."""
    layout = run_layout(spec)
    v = layout.check(vector)
    values = v.tolist()
    s = (lambda block: values[layout.offset(block)])
    n = len(spec.components)
    last = None
    if s("last_defined") > 0.5:
        last = Transition(int(s("last_episode")), int(s("last_decision")),
                          _key(values, layout.offset("last_state"), n), int(s("last_action")),
                          _key(values, layout.offset("last_next_state"), n), s("last_reward"),
                          s("last_duration"), outcome_from_code(s("last_outcome")))
    return RunState(episode=int(s("episode")), running=s("running") > 0.5,
                    outcome=outcome_from_code(s("outcome")), decision=int(s("decision")),
                    key=_key(values, layout.offset("key"), n) if s("key_defined") > 0.5 else "",
                    action=int(s("action")), decided_at=s("decided_at"), started_at=s("started_at"),
                    ended_at=s("ended_at"), mmi_reward=s("mmi_reward"),
                    stimulus_seen=s("stimulus_seen") > 0.5, invocation=int(s("invocation")),
                    lost_since=s("lost_since") if s("lost_defined") > 0.5 else None,
                    commands=tuple(values[layout.offset("commands"):layout.offset("commands") + n]),
                    last=last,
                    history=tuple(history))
