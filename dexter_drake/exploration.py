"""The pure step of a model exploration program (paper, Sec. III-A).

A model exploration program is an MDP whose state is one predicate per
affordance model (Eq. 3): X before any experience, "-" when the action's
features are undefined now (no stimulus), 0 while the model's variance is
changing and 1 once |Sigma-dot| <= epsilon_m. Its actions are the behaviours
plus a free NOOP (last). Its reward is an intrinsic reward (default r_aff,
Eq. 4) and it is learned with epsilon-greedy tabular Q-learning.

`explore_step` is one decision: it takes the outcome of the action just taken
(did it succeed, how much did its model's variance change) and returns the new
program state, the reward and the next action. The LeafSystem
`dexter_drake.systems.explorer.ModelExplorer` calls it inside a discrete update
event; the benchmark's plain loop calls it directly.

Normalisation (Sec. IV-A: "The change in variance after each action was
normalized to the maximum value observed during each trial across all
affordance models"): the raw |Sigma-dot| is divided by the running maximum of
|Sigma-dot| seen so far in the trial over all models (causal: a robot cannot
know the trial's future maximum). Quiescence is tested on the same normalised
change. See docs/interpretation.md for the alternatives and their effect.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Sequence

import numpy as np

from dexter_drake.change_noise import effective_dimension, log_trace_change_spread
from dexter_drake.intrinsic_reward import IntrinsicReward, RewardInput, make_reward, prediction_error
from dexter_drake.predicate import (QUIESCENT, STATE_SIZE, TRANSIENT, UNDEFINED, Predicate,
                                    QuiescenceConfig, initial_state, parse_state, predicate_of,
                                    quiescence_step, state_symbol)
from dexter_drake.predicate import _BY_VALUE
from dexter_drake.qlearning import (QTable, epsilon_greedy, key_index, pack_qtable,
                                    predicate_state_keys, qtable_blocks, unpack_qtable)
from dexter_drake.scenario import Exploration
from dexter_drake.state_layout import StateLayout

NOOP = "NOOP"

#: What the change in variance is divided by before the reward and the predicate.
#:   "running_max": the largest |Sigma-dot| seen so far in the trial, all models.
#:   "running_max_data": the same, but the change from the prior to the first
#:       data estimate (a model's first `min_samples` updates) does not enter
#:       the maximum (it is capped at 1).
#:   "per_model": each model's change over its own largest change so far (a
#:       reading of the mechanism: a model's quiescence follows its own variance,
#:       never another model's maximum; docs/interpretation.md).
#:   "none": no normalisation (raw model units).
NORMALISATIONS = ("running_max", "running_max_data", "per_model", "none")

#: How the perceived context can turn a quiescent model's predicate back to 0
#: (paper: the robot is "surprised" when the red ball's "location varies from
#: its estimated model"):
#:   "likelihood": the context's p-value under the model is below surprise_alpha;
#:   "change": folding the context in would change Sigma by more than epsilon_m;
#:   "none": only executions change predicates (the literal reading).
SURPRISES = ("likelihood", "change", "none")

#: The form of the program's action values:
#:   "joint": one Q table over the whole predicate state (the paper's tabular program);
#:   "factored": one Q table per model's predicate, Q(s, a) = sum_i Q_i(s_i, a), each
#:       component moved by 1/n of the TD error (a linear Q over one-hot predicates), so
#:       with n models it learns over 4n entries per action instead of 4^n.
Q_FORMS = ("joint", "factored")

#: How a model's (filtered) change is judged quiescent:
#:   "threshold": |Sigma-dot| <= epsilon_m (the paper's test);
#:   "sampling_noise": |Sigma-dot| + noise_z * s_n <= epsilon_m, s_n the spread a
#:       stationary model's log-trace change has at its sample count n
#:       (`change_noise.log_trace_change_spread`): the change is below epsilon_m
#:       even allowing for the estimate's own sampling noise (a reading of the
#:       mechanism, docs/interpretation.md). Needs magnitude "log_trace",
#:       normalisation "none" and prior "replace" (what s_n is derived for).
QUIESCENCE_TESTS = ("threshold", "sampling_noise")

# Purposes of the random streams drawn by the explorer (see qlearning.rng_stream).
RNG_CHOICE = 1
_P_INDEX = 4  # the predicate's slot in a quiescence-detector state (predicate.py layout)

#: The one set of defaults: the scenario's `exploration:` block (`scenario.Exploration`).
_DEFAULTS = Exploration()


@dataclasses.dataclass(frozen=True)
class ExplorerConfig:
    """Parameters of a model exploration program.

    Every default but `min_samples` is the scenario's (`scenario.Exploration`, the
    one place they are set and documented); the notes below say what each means.

    Attributes:
        actions: behaviour names; NOOP is appended by `action_names`.
        epsilon: epsilon-greedy rate (paper: 0.05).
        rho: cost of each non-NOOP action (paper: 0.05).
        epsilon_m: quiescence threshold on the normalised |Sigma-dot| (paper: 0.1).
        learning_rate: Q-learning alpha (paper: not given; default 0.5).
        discount: Q-learning gamma (paper: not given; default 0: the reward is
            non-stationary and the paper wants greedy information gathering).
        normalisation: one of `NORMALISATIONS`.
        hold: consecutive quiet executions needed for predicate 1 (1: the
            paper's single test between successive executions).
        reward: name of the intrinsic reward (`intrinsic_reward.make_reward`).
        reward_options: the reward's options, as (name, value) pairs.
        q_initial: value of an unvisited (state, action) (optimistic initial values).
        min_samples: samples a model needs before it can be quiescent.
        filter_time_constant: time constant of the low-pass filter on the
            normalised change before the epsilon_m test, in executions (0: no
            filter, the paper's test between successive executions; 1: the
            filtered rate moves halfway to each new change).
        surprise: how a perceived context turns a quiescent predicate back
            to 0 (one of `SURPRISES`; see `explore_step`).
        surprise_alpha: the "likelihood" test's significance level.
        quiescence_on: what epsilon_m is compared with: the "normalised"
            change (the one r_aff uses) or the "raw" change in model units.
        q_form: one of `Q_FORMS`.
        quiescence_test: one of `QUIESCENCE_TESTS`.
        noise_z: the "sampling_noise" test's multiple of the spread s_n (1.645:
            the change is below epsilon_m at one-sided 95 % confidence).
    """

    actions: tuple[str, ...]
    epsilon: float = _DEFAULTS.epsilon
    rho: float = _DEFAULTS.rho
    epsilon_m: float = _DEFAULTS.epsilon_m
    learning_rate: float = _DEFAULTS.learning_rate
    discount: float = _DEFAULTS.discount
    normalisation: str = _DEFAULTS.normalisation
    hold: int = _DEFAULTS.hold
    reward: str = _DEFAULTS.reward
    reward_options: tuple[tuple[str, float], ...] = ()  # the scenario's {} as pairs
    q_initial: float = _DEFAULTS.q_initial
    min_samples: int = 2
    surprise: str = _DEFAULTS.surprise
    surprise_alpha: float = _DEFAULTS.surprise_alpha
    filter_time_constant: float = _DEFAULTS.filter_time_constant
    quiescence_on: str = _DEFAULTS.quiescence_on
    q_form: str = _DEFAULTS.q_form
    quiescence_test: str = _DEFAULTS.quiescence_test
    noise_z: float = _DEFAULTS.noise_z

    def __post_init__(self):
        if self.normalisation not in NORMALISATIONS:
            raise ValueError(f"normalisation must be one of {NORMALISATIONS}, got {self.normalisation!r}")
        if self.quiescence_on not in ("normalised", "raw"):
            raise ValueError(f"quiescence_on must be 'normalised' or 'raw', got {self.quiescence_on!r}")
        if self.surprise not in SURPRISES:
            raise ValueError(f"surprise must be one of {SURPRISES}, got {self.surprise!r}")
        if self.hold < 1:
            raise ValueError(f"hold must be >= 1, got {self.hold}")
        if self.q_form not in Q_FORMS:
            raise ValueError(f"q_form must be one of {Q_FORMS}, got {self.q_form!r}")
        if self.quiescence_test not in QUIESCENCE_TESTS:
            raise ValueError(f"quiescence_test must be one of {QUIESCENCE_TESTS}, got {self.quiescence_test!r}")
        if not (math.isfinite(self.noise_z) and self.noise_z >= 0.0):
            raise ValueError(f"noise_z must be finite and >= 0, got {self.noise_z}")
        if self.quiescence_test == "sampling_noise" and (self.normalisation != "none"
                                                         or self.quiescence_on != "normalised"):
            raise ValueError("quiescence_test 'sampling_noise' needs normalisation 'none' and quiescence_on "
                             "'normalised' (its spread is that of the unnormalised log-trace change), got "
                             f"{self.normalisation!r} and {self.quiescence_on!r}")

    def make_reward(self) -> IntrinsicReward:
        """The configured intrinsic reward with its options."""
        return make_reward(self.reward, dict(self.reward_options))

    @property
    def action_names(self) -> tuple[str, ...]:
        """The behaviours, then NOOP."""
        return tuple(self.actions) + (NOOP,)

    @property
    def noop(self) -> int:
        return len(self.actions)

    def quiescence_at(self, count: int, covariance: np.ndarray | None) -> QuiescenceConfig:
        """The detector's parameters for an update that left its model with `count` samples
        and `covariance` (model units): `quiescence()`, or for the "sampling_noise" test the
        threshold epsilon_m - noise_z * s_n (0 when the noise alone exceeds epsilon_m)."""
        if self.quiescence_test == "threshold":
            return self.quiescence()
        if covariance is None:
            raise ValueError("quiescence_test 'sampling_noise' needs the model after the update (after=)")
        spread = log_trace_change_spread(count, effective_dimension(covariance))
        return QuiescenceConfig(epsilon=max(self.epsilon_m - self.noise_z * spread, 0.0), hold=float(self.hold),
                                filter_time_constant=self.filter_time_constant)

    def quiescence(self) -> QuiescenceConfig:
        # One sample per execution (dt = 1); `hold` quiet samples give 1. Made once per
        # config (it is asked for at every update; the config is frozen).
        made = self.__dict__.get("_quiescence")
        if made is None:
            made = QuiescenceConfig(epsilon=self.epsilon_m, hold=float(self.hold),
                                    filter_time_constant=self.filter_time_constant)
            object.__setattr__(self, "_quiescence", made)
        return made


@dataclasses.dataclass
class ExplorerState:
    """Everything a model exploration program knows; lives in Drake abstract state.

    Attributes:
        q: the Q table over predicate-state keys.
        detectors: (n_models, STATE_SIZE) quiescence-detector states.
        normaliser: running max of |raw Sigma-dot| over all models (0: none yet).
        step: decisions taken so far.
        state_key: the current predicate state, e.g. "0X-".
        action: the action chosen for the next step.
        executions: executions per action so far (NOOP included).
        first_quiescence_execution: per model, executions of its action when it
            first quiesced (-1: not yet).
        first_quiescence_step: per model, the step index of that event (-1).
        last_quiescence_execution: per model, executions of its action at its
            latest transition to 1 (-1: none yet). If the model is quiescent
            at the end of a trial, this counts the executions it took to settle.
        model_normaliser: per model, its own running max |raw Sigma-dot| (the
            "per_model" normalisation; zeros: none yet).
        reward_scale: running max of the reward family's |interest| (0: none
            yet), what a normalising family divides by.
        errors: per action, the prediction errors of its updates so far
            (model units^2, oldest first), for learning progress.
    """

    q: QTable
    detectors: np.ndarray
    normaliser: float
    step: int
    state_key: str
    action: int
    executions: np.ndarray
    first_quiescence_execution: np.ndarray
    first_quiescence_step: np.ndarray
    last_quiescence_execution: np.ndarray
    reward_scale: float = 0.0
    errors: tuple[tuple[float, ...], ...] = ()
    model_normaliser: np.ndarray | None = None

    def __post_init__(self):
        if self.model_normaliser is None:
            self.model_normaliser = np.zeros(self.detectors.shape[0])

    def copy(self) -> "ExplorerState":
        return self._with_q(self.q.copy())

    def next_state(self) -> "ExplorerState":
        """A copy for `explore_step` to change: the Q table's rows are shared until written
        (`QTable.update` and `_factored_update` replace a row before changing it)."""
        return self._with_q(QTable(self.q.actions, dict(self.q.values), self.q.initial))

    def _with_q(self, q: QTable) -> "ExplorerState":
        """A copy of everything but the Q table, which is `q`."""
        return ExplorerState(q, self.detectors.copy(), self.normaliser, self.step,
                             self.state_key, self.action, self.executions.copy(),
                             self.first_quiescence_execution.copy(), self.first_quiescence_step.copy(),
                             self.last_quiescence_execution.copy(), self.reward_scale, self.errors,
                             self.model_normaliser.copy())

    def predicates(self, defined: Sequence[bool] | None = None) -> list[Predicate]:
        return _predicates(self.detectors, defined)


@dataclasses.dataclass(frozen=True, init=False)
class StepRecord:
    """What one decision saw and did, for logs and figures.

    Attributes:
        step: index of the action that was evaluated (0-based).
        action: that action's index.
        success: it earned MMI reward.
        reward: the intrinsic reward it earned.
        change: normalised |Sigma-dot| per model this step (0 for models not updated).
        predicates: the predicate state after the step.
        next_action: the action chosen for the next step.
    """

    step: int
    action: int
    success: bool
    reward: float
    change: np.ndarray
    predicates: tuple[int, ...]
    next_action: int

    def __init__(self, step: int, action: int, success: bool, reward: float, change: np.ndarray,
                 predicates: tuple[int, ...], next_action: int):
        # __dict__ filled at once: the frozen dataclass's __init__ (a setattr per field) costs more.
        self.__dict__.update(step=step, action=action, success=success, reward=reward, change=change,
                             predicates=predicates, next_action=next_action)


def _predicates(detectors: np.ndarray, defined: Sequence[bool] | None) -> list[Predicate]:
    out = []
    for i, value in enumerate(detectors[:, _P_INDEX].tolist()):  # = predicate_of(detectors[i])
        p = _BY_VALUE.get(value)
        if p is None:
            p = Predicate.from_value(value)
        if defined is not None and not defined[i]:
            p = UNDEFINED
        out.append(p)
    return out


def needs_models(config: ExplorerConfig, reward_fn: IntrinsicReward | None = None) -> bool:
    """Whether `explore_step` reads the action's model before and after its update (`before`,
    `after`, `features`): for a reward family that reads models, or the "sampling_noise" test."""
    reward_fn = reward_fn or config.make_reward()
    return bool(getattr(reward_fn, "needs_models", False)) or config.quiescence_test == "sampling_noise"


def initial_explorer_state(config: ExplorerConfig) -> ExplorerState:
    """The program before any experience: every model X, an empty Q table."""
    n = len(config.actions)
    detectors = np.tile(initial_state(), (n, 1))
    key = state_symbol([Predicate.UNKNOWN] * n)
    initial = config.q_initial / n if config.q_form == "factored" else config.q_initial
    return ExplorerState(q=QTable(config.action_names, initial=initial), detectors=detectors,
                         normaliser=0.0, step=0, state_key=key, action=-1,
                         executions=np.zeros(n + 1, dtype=np.int64),
                         first_quiescence_execution=np.full(n, -1, dtype=np.int64),
                         first_quiescence_step=np.full(n, -1, dtype=np.int64),
                         last_quiescence_execution=np.full(n, -1, dtype=np.int64),
                         errors=((),) * n)


def action_values(q: QTable, state_key: str, config: ExplorerConfig) -> np.ndarray:
    """Q(state, .): the joint table's row, or the factored components' sum."""
    if config.q_form == "factored":
        return sum(q.q(f"{i}:{c}") for i, c in enumerate(state_key))
    return q.q(state_key)


def _factored_update(q: QTable, key: str, action: int, reward: float, next_key: str,
                     config: ExplorerConfig) -> None:
    """One TD step of the summed Q: every component of `key` moves by lr * delta / n."""
    target = reward + config.discount * float(np.max(action_values(q, next_key, config)))
    delta = target - float(action_values(q, key, config)[action])
    for i, c in enumerate(key):
        row = q.q(f"{i}:{c}")
        row[action] += config.learning_rate * delta / len(key)
        q.values[f"{i}:{c}"] = row


def choose_action(state: ExplorerState, config: ExplorerConfig, rng: np.random.Generator) -> int:
    """Epsilon-greedy over Q(state_key, .)."""
    row = state.q.values.get(state.state_key) if config.q_form == "joint" else None
    values = row if row is not None else action_values(state.q, state.state_key, config)  # read, not written
    return epsilon_greedy(values, config.epsilon, rng)


def first_action(config: ExplorerConfig, rng: np.random.Generator) -> ExplorerState:
    """The initial state with its first action chosen."""
    state = initial_explorer_state(config)
    state.action = choose_action(state, config, rng)
    return state


def explore_step(state: ExplorerState, config: ExplorerConfig, *, success: bool, raw_change: float,
                 defined: Sequence[bool], rng: np.random.Generator, model_count: int = 2,
                 predicted: Sequence[float] | None = None,
                 context_p: Sequence[float] | None = None,
                 reward_fn: IntrinsicReward | None = None, features: Sequence[float] | None = None,
                 before=None, after=None) -> tuple[ExplorerState, StepRecord]:
    """Evaluates the action `state.action` and chooses the next one.

    Args:
        state: the program state; not modified.
        config: the program's parameters.
        success: the action earned MMI reward, so its model was updated.
        raw_change: Sigma(M_t) - Sigma(M_{t-1}) of the action's model (model
            units); ignored unless `success`. NaN counts as "no update".
        defined: per model, whether its features are defined now (a stimulus is
            present); False gives the "-" predicate.
        rng: the stream for this decision (epsilon-greedy draw).
        model_count: samples in the action's model after the update. A model
            with fewer than `config.min_samples` samples stays transient (0):
            one sample does not define a change between successive estimates.
        predicted: per model, the raw Sigma-dot that folding in the features
            perceived now would cause (NaN: undefined). With surprise "change",
            a quiescent model whose predicted normalised change exceeds
            epsilon_m shows 0 in the state: the context it sees no longer fits it.
        context_p: per model, the p-value of the perceived features under the
            model (NaN: undefined). With surprise "likelihood", a quiescent
            model whose p-value is below surprise_alpha shows 0.
        reward_fn: the intrinsic reward (default: `config.make_reward()`).
        features: the features folded into the action's model, in model units
            (`GaussianAffordanceModel.scale`); with `before`, they give the
            update's prediction error.
        before, after: the action's model before and after the update, for
            the reward families that read models (`reward_fn.needs_models`) and
            the "sampling_noise" quiescence test (`needs_models`).

    Returns:
        The new state and a record of the step.
    """
    reward_fn = reward_fn or config.make_reward()
    new = state.next_state()
    n = len(config.actions)
    a = state.action
    if not 0 <= a <= n:
        raise ValueError(f"no pending action (got {a}); call first_action first")
    is_noop = a == config.noop
    updated = bool(success) and not is_noop and math.isfinite(raw_change)
    raw = abs(float(raw_change)) if updated else 0.0
    if updated and config.normalisation == "running_max":
        new.normaliser = max(new.normaliser, raw)
        change = raw / new.normaliser if new.normaliser > 0.0 else 0.0
    elif updated and config.normalisation == "running_max_data":
        # The step from the unit-variance prior to the first data estimate says
        # nothing about the data's variability: it does not set the scale.
        if model_count > config.min_samples:
            new.normaliser = max(new.normaliser, raw)
        change = min(raw / new.normaliser, 1.0) if new.normaliser > 0.0 else 1.0
    elif updated and config.normalisation == "per_model":
        new.normaliser = max(new.normaliser, raw)
        new.model_normaliser[a] = max(new.model_normaliser[a], raw)
        change = raw / new.model_normaliser[a] if new.model_normaliser[a] > 0.0 else 0.0
    else:
        change = raw
    changes = np.zeros(n)
    new.executions[a] += 1
    if updated:
        changes[a] = change
        if model_count < config.min_samples:
            new.detectors[a] = initial_state()
            new.detectors[a][_P_INDEX] = TRANSIENT
        else:
            rate = raw if config.quiescence_on == "raw" else change
            detector = (config.quiescence() if config.quiescence_test == "threshold" else
                        config.quiescence_at(model_count, None if after is None else after.covariance()))
            new.detectors[a] = quiescence_step(new.detectors[a], 0.0, 1.0, detector, rate=rate)
        now_quiet = predicate_of(new.detectors[a]) == QUIESCENT
        if now_quiet and new.first_quiescence_execution[a] < 0:
            new.first_quiescence_execution[a] = new.executions[a]
            new.first_quiescence_step[a] = state.step
        if now_quiet and predicate_of(state.detectors[a]) != QUIESCENT:
            new.last_quiescence_execution[a] = new.executions[a]
    error = math.nan  # a prediction from data: the model before had at least one sample
    if updated and features is not None and before is not None and before.count >= 1:
        error = prediction_error(features, before)
    past = state.errors[a] if a < len(state.errors) else ()
    x = RewardInput(a, is_noop, updated, change, raw, config.rho,
                    None if features is None else np.asarray(features, float), before, after,
                    int(new.executions[a]), past, error)
    interest = getattr(reward_fn, "interest", None)
    if interest is None:  # a plain callable reward
        reward = float(reward_fn(x))
    elif is_noop:
        reward = 0.0
    else:
        v = float(interest(x))
        if getattr(reward_fn, "normalise", False):
            if updated and getattr(reward_fn, "needs_models", False) and model_count <= config.min_samples:
                # The step from the prior to the first data estimates says nothing about the
                # data's variability: it does not set the scale and earns at most 1 (as
                # normalisation "running_max_data" treats r_aff's change).
                scale = new.reward_scale
                v = float(np.clip(v / scale, -1.0, 1.0)) if scale > 0.0 else float(np.sign(v))
            else:
                new.reward_scale = max(new.reward_scale, abs(v))
                v = v / new.reward_scale if new.reward_scale > 0.0 else 0.0
        reward = v - config.rho
    if math.isfinite(error):
        new.errors = new.errors[:a] + (past + (error,),) + new.errors[a + 1:]
    if not math.isfinite(reward):
        raise ValueError(f"intrinsic reward {reward_fn.name} gave {reward}")
    preds = _predicates(new.detectors, defined)
    for i, p in enumerate(preds):
        if p != QUIESCENT:
            continue
        scale = (1.0 if config.normalisation == "none" or config.quiescence_on == "raw" else
                 new.model_normaliser[i] if config.normalisation == "per_model" else new.normaliser)
        if config.surprise == "change" and predicted is not None and scale > 0.0:
            c = float(predicted[i])
            if math.isfinite(c) and abs(c) / scale > config.epsilon_m:
                preds[i] = TRANSIENT
        elif config.surprise == "likelihood" and context_p is not None:
            q = float(context_p[i])
            if math.isfinite(q) and q < config.surprise_alpha:
                preds[i] = TRANSIENT
    new.state_key = state_symbol(preds)
    if config.q_form == "factored":
        _factored_update(new.q, state.state_key, a, reward, new.state_key, config)
    else:
        new.q.update(state.state_key, a, reward, new.state_key, config.learning_rate, config.discount,
                     copy_row=True)
    new.step = state.step + 1
    new.action = choose_action(new, config, rng)
    record = StepRecord(step=state.step, action=a, success=updated, reward=reward, change=changes,
                        predicates=tuple(map(int, preds)), next_action=new.action)
    return new, record


# ---------------------------------------------------------------------------
# The program and its last step as numeric state (the ModelExplorer's
# discrete state groups; layouts below, documented in docs/schemas.md).

def program_layout(config: ExplorerConfig) -> StateLayout:
    """Layout of an `ExplorerState` over n models and n + 1 actions (NOOP last).

    Blocks: the Q table (`qlearning.qtable_blocks`: q_initial, q_row (R),
    q (R, n + 1); R = 4^n predicate states for q_form "joint", 4n (model,
    predicate) pairs for "factored", rows `q_keys(config)`); detectors (n, `predicate.STATE_SIZE`: each model's
    quiescence-detector state, `predicate.py` layout); normaliser (the running
    maximum of |raw Sigma-dot|, 0 before any); step; state_key (n predicate
    values of the current state); action (pending, -1 before the first);
    executions (n + 1); first_quiescence_execution, first_quiescence_step,
    last_quiescence_execution (n each, -1: not yet); reward_scale (the
    reward family's running maximum |interest|, 0 before any);
    model_normaliser (n: each model's own running maximum |raw Sigma-dot|). The reward
    families' prediction-error histories (`ExplorerState.errors`) grow with
    every update: no fixed vector holds them (see `systems/explorer.py`).
    """
    return _program_layout(len(config.actions), config.q_form)


def q_keys(config: ExplorerConfig) -> tuple[str, ...]:
    """The Q table's row keys in layout order: predicate states, or "i:s" for q_form "factored"."""
    return _q_keys(len(config.actions), config.q_form)


@functools.lru_cache(maxsize=None)
def _q_keys(n: int, q_form: str) -> tuple[str, ...]:
    if q_form == "factored":
        return tuple(f"{i}:{s}" for i in range(n) for s in "X-01")
    return predicate_state_keys(n)


@functools.lru_cache(maxsize=None)
def _program_layout(n: int, q_form: str) -> StateLayout:
    rows = 4 * n if q_form == "factored" else 4 ** n
    return StateLayout("ExplorerProgram", qtable_blocks(rows, n + 1) + (
        ("detectors", (n, STATE_SIZE)), ("normaliser", ()), ("step", ()), ("state_key", (n,)),
        ("action", ()), ("executions", (n + 1,)), ("first_quiescence_execution", (n,)),
        ("first_quiescence_step", (n,)), ("last_quiescence_execution", (n,)), ("reward_scale", ()),
        ("model_normaliser", (n,))))


def program_to_vector(state: ExplorerState, config: ExplorerConfig) -> np.ndarray:
    """`state` in `program_layout(config)`."""
    layout = program_layout(config)
    n = len(config.actions)
    v = layout.zeros()
    pack_qtable(layout, v, state.q, q_keys(config))
    _small_blocks_into(layout, v, state)
    return v


def program_changes_into(vector: np.ndarray, before: ExplorerState, after: ExplorerState,
                         config: ExplorerConfig) -> None:
    """Turns `vector`, `before` in `program_layout(config)`, into `after` in place, where
    `after = explore_step(before, ...)[0]`: the Q rows that step can write (the joint row of
    `before.state_key`, or its factored components) and every block but the Q table, which is
    all a step changes. The result equals `program_to_vector(after, config)`, bit for bit."""
    layout, index, q, present, width = _row_places(len(config.actions), config.q_form)
    rows = ([before.state_key] if config.q_form == "joint"
            else [f"{i}:{c}" for i, c in enumerate(before.state_key)])
    for key in rows:
        row = after.q.values.get(key)
        if row is not None:
            i = index[key]
            vector[q + i * width:q + (i + 1) * width] = row
            vector[present + i] = 1.0
    _small_blocks_into(layout, vector, after)


@functools.lru_cache(maxsize=None)
def _row_places(n: int, q_form: str) -> tuple[StateLayout, dict[str, int], int, int, int]:
    """(layout, row index of each Q key, offset of the Q block, of its presence flags, row width)."""
    layout = _program_layout(n, q_form)
    return layout, key_index(_q_keys(n, q_form)), layout.offset("q"), layout.offset("q_row"), n + 1


def _small_blocks_into(layout: StateLayout, v: np.ndarray, state: ExplorerState) -> None:
    """Writes every block of `program_layout` but the Q table: the blocks after it, at once."""
    n = state.detectors.shape[0]
    values = (state.detectors.reshape(-1).tolist() + [state.normaliser, state.step]
              + [_PREDICATE_VALUE[s] for s in state.state_key] + [state.action]
              + state.executions.tolist() + state.first_quiescence_execution.tolist()
              + state.first_quiescence_step.tolist() + state.last_quiescence_execution.tolist()
              + [state.reward_scale] + state.model_normaliser.tolist())
    start = layout.offset("detectors")
    if len(values) != layout.size - start or len(state.state_key) != n:
        raise ValueError(f"{layout.name}: the state does not fit the layout")
    v[start:] = values  # the order of _program_layout's blocks after the Q table


#: A state key's symbol -> the predicate's value as a float (`parse_state`, as floats).
_PREDICATE_VALUE = {p.symbol: float(p) for p in Predicate}


def program_from_vector(vector, config: ExplorerConfig,
                        errors: tuple[tuple[float, ...], ...] | None = None) -> ExplorerState:
    """Inverse of `program_to_vector` (the same numbers, bit for bit), with the
    prediction-error histories given apart (default: none yet)."""
    layout = program_layout(config)
    v = layout.check(vector)
    n = len(config.actions)
    ints = {block: layout.get(v, block).astype(np.int64) for block in (
        "executions", "first_quiescence_execution", "first_quiescence_step", "last_quiescence_execution")}
    return ExplorerState(q=unpack_qtable(layout, v, config.action_names, q_keys(config)),
                         detectors=np.array(layout.get(v, "detectors")),
                         normaliser=layout.scalar(v, "normaliser"), step=int(layout.scalar(v, "step")),
                         state_key=state_symbol(layout.get(v, "state_key")),
                         action=int(layout.scalar(v, "action")),
                         reward_scale=layout.scalar(v, "reward_scale"),
                         model_normaliser=np.array(layout.get(v, "model_normaliser")),
                         errors=((),) * n if errors is None else tuple(errors), **ints)


@functools.lru_cache(maxsize=None)
def record_layout(n_models: int) -> StateLayout:
    """Layout of the last `StepRecord`: has_record (0: no step yet), step, action,
    success (0/1), reward, change (n), predicates (n), next_action."""
    return StateLayout("ExplorerStep", (
        ("has_record", ()), ("step", ()), ("action", ()), ("success", ()), ("reward", ()),
        ("change", (n_models,)), ("predicates", (n_models,)), ("next_action", ())))


def record_to_vector(record: StepRecord | None, n_models: int) -> np.ndarray:
    """`record` in `record_layout(n_models)` (all zeros for None)."""
    if record is None:
        return record_layout(n_models).zeros()
    change, predicates = np.asarray(record.change, float).tolist(), list(record.predicates)
    if len(change) != n_models or len(predicates) != n_models:
        raise ValueError(f"a record of {n_models} models has {len(change)} changes, {len(predicates)} predicates")
    # record_layout's order: has_record, step, action, success, reward, change, predicates, next_action
    return np.array([1.0, record.step, record.action, float(record.success), record.reward]
                    + change + predicates + [record.next_action], float)


def record_from_vector(vector, n_models: int) -> StepRecord | None:
    """Inverse of `record_to_vector`."""
    if type(vector) is np.ndarray and vector.shape == (3 + 2 * n_models + 3,) and vector.dtype == np.float64:
        values = vector.tolist()  # (a state vector as it is: record_layout(n_models).check's result)
    else:
        values = record_layout(n_models).check(vector).tolist()
    if values[0] < 0.5:
        return None
    # record_layout's order: has_record, step, action, success, reward, change, predicates, next_action
    n = n_models
    return StepRecord(int(values[1]), int(values[2]), values[3] > 0.5, values[4], np.array(values[5:5 + n]),
                      tuple(map(int, values[5 + n:5 + 2 * n])), int(values[5 + 2 * n]))
