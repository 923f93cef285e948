"""The model exploration algorithm as a plain loop: the fast path of `dexter-drake claims`.

The same pure functions the Drake systems call (the sampled world, the Gaussian
affordance models, `explore_step`), in a Python for-loop with no Diagram,
Context or events, so many seeds of the three experiments run in seconds. Its
per-step records equal those of the Diagram (`diagrams/sampled_exploration.py`)
step for step, which `tests/test_exploration_loop.py` checks on several seeds;
the claims are therefore measured on the same algorithm the Diagram runs.

Beside the arrays the Diagram run returns, the loop records every quiescence
event (a model's predicate turning to 1 after one of its executions) with what
explains it (`QUIESCENCE_FIELDS`): the paper's mechanism is that a model
quiesces when its own variance has converged, and the running-maximum
normaliser can instead make a change small because another model once changed
more.
"""

from __future__ import annotations

import math

import numpy as np

from dexter_drake.affordance import GaussianAffordanceModel, ModelConfig
from dexter_drake.exploration import RNG_CHOICE, ExplorerConfig, explore_step, first_action, needs_models
from dexter_drake.predicate import QUIESCENT
from dexter_drake.qlearning import ReusedStream
from dexter_drake.sampled_world import Calibration, SampledWorld
from dexter_drake.scenario import Scenario
from dexter_drake.step_columns import StepColumns

_QUIET = float(QUIESCENT)  # a detector's predicate slot as it holds QUIESCENT (compared as floats)

#: Columns of a trial's `quiescence_events` array, one row per event:
#:   model: the model's index; step: the step index of the execution;
#:   executions: executions of its action so far; count: its samples;
#:   raw: |Sigma-dot| of that update (model units);
#:   relative: |Sigma-dot| / Sigma before the update (scale-free);
#:   own_change: |Sigma-dot| over the model's own largest |Sigma-dot| so far;
#:   by_other: 1 when the trial's shared normaliser (normalisation running_max or
#:       running_max_data) was set by another model and the change over the
#:       model's own maximum exceeds epsilon_m (the shared normaliser, not the
#:       model's own convergence, made the change small); always 0 otherwise.
QUIESCENCE_FIELDS = ("model", "step", "executions", "count", "raw", "relative", "own_change", "by_other")


class _PerModel:
    """Per model, `check(model, its features in the step's context)`, computed when read (the
    loop sets `context` at every step)."""

    def __init__(self, models, check):
        self._models, self._check = models, check
        self.context = np.zeros((0, 7))

    def __len__(self) -> int:
        return len(self._models)

    def __getitem__(self, i: int) -> float:
        m = self._models[i]
        return self._check(m, self.context[i, :m.dim])


def run_trial_plain(scenario: Scenario, calibration: Calibration, config: ExplorerConfig,
                    model_config: ModelConfig, seed: int, trial: int, actions: int,
                    columns_folder: str | None = None, chunk_rows: int | None = None) -> dict[str, np.ndarray]:
    """One trial of `actions` actions; the arrays of a Diagram trial plus `quiescence_events`.

    `columns_folder`, `chunk_rows`: stream the five per-step arrays to files there, as the
    Diagram's `run_trial` does (they are then `step_columns.ColumnFile`s); None: in memory.

    Returns:
        action, success, reward (steps,); change, predicates (steps, n);
        first_quiescence_execution, first_quiescence_step,
        settled_quiescence_execution (n,); executions (n + 1,);
        quiescence_events (events, len(QUIESCENCE_FIELDS)).
    """
    world = SampledWorld(scenario, calibration, config.actions)
    n = len(config.actions)
    models = [GaussianAffordanceModel(world.feature_dim(i),
                                      ModelConfig(model_config.prior, model_config.prior_weight,
                                                  model_config.magnitude, world.model_scale(i)))
              for i in range(n)]
    choice = ReusedStream()  # the explorer's choice stream of each step, rng_stream(seed, trial, step, RNG_CHOICE)
    state = first_action(config, choice.at(seed, trial, 0, RNG_CHOICE))
    reward_fn = config.make_reward()
    reads_models = needs_models(config, reward_fn)
    columns = StepColumns(actions, n, columns_folder, chunk_rows)
    own_max = np.zeros(n)
    owner = -1  # the model that set the shared normaliser (-1: none, or no shared normaliser)
    shared = config.normalisation in ("running_max", "running_max_data")
    events = []
    # explore_step reads only the surprise test's own input (the other is not computed), and
    # only a quiescent model's (computed when read); the p-values only as `p < surprise_alpha`.
    surprise, surprise_kw = None, {}
    if config.surprise == "change":
        surprise = _PerModel(models, GaussianAffordanceModel.predicted_change)
        surprise_kw = {"predicted": surprise}
    elif config.surprise == "likelihood":
        alpha = config.surprise_alpha
        surprise = _PerModel(models, lambda m, x: m.context_surprise(x, alpha))
        surprise_kw = {"context_p": surprise}
    for k in range(actions):
        a = state.action
        out = world.outcome(k, a, seed, trial)
        raw, count, sigma_before, kw = math.nan, 0, math.nan, {}
        if out.success:
            sigma_before = models[a].magnitude
            before = models[a].copy() if reads_models else None
            raw = models[a].update(out.features)
            count = models[a].count
            if before is not None:  # a reward family or a quiescence test that reads the models
                kw = {"before": before, "after": models[a].copy(), "features": models[a].scale(out.features)}
        if surprise is not None:
            surprise.context = out.context
        was_quiet = a < n and float(state.detectors[a][4]) == _QUIET
        normaliser = state.normaliser
        state, rec = explore_step(state, config, success=out.success, raw_change=raw,
                                  defined=out.defined, rng=choice.at(seed, trial, k + 1, RNG_CHOICE),
                                  model_count=count, **surprise_kw,
                                  reward_fn=reward_fn, **kw)
        columns.append(rec)
        if rec.success:
            r = abs(raw)
            if shared and state.normaliser > normaliser:
                owner = a
            own_max[a] = max(own_max[a], r)
            if float(state.detectors[a][4]) == _QUIET and not was_quiet:
                own = r / own_max[a] if own_max[a] > 0 else 0.0
                rel = r / abs(sigma_before) if sigma_before != 0 else math.inf
                events.append((a, k, state.executions[a], count, r, rel, own,
                               float(0 <= owner != a and own > config.epsilon_m)))
    return {**columns.arrays(),
            "first_quiescence_execution": state.first_quiescence_execution.copy(),
            "first_quiescence_step": state.first_quiescence_step.copy(),
            "settled_quiescence_execution": np.where(
                [p == 1 for p in state.predicates()], state.last_quiescence_execution, -1),
            "executions": state.executions.copy(),
            "quiescence_events": np.array(events, float).reshape(-1, len(QUIESCENCE_FIELDS))}
