"""A plain numpy loop of the model exploration algorithm, for the benchmark only.

The same pure functions the Drake systems call (sampled world, Gaussian
affordance models, `explore_step`), in a Python for-loop with no Diagram,
Context or events. `bench_exploration` compares its cost per action with the
Diagram explorer's; the project's results always come from the Diagram
(`dexter_drake.app.reproduce`). Its per-step records equal the Diagram's, which a
test checks, so the comparison is of the same algorithm.
"""

from __future__ import annotations

import math

import numpy as np

from dexter_drake.affordance import GaussianAffordanceModel, ModelConfig
from dexter_drake.exploration import RNG_CHOICE, ExplorerConfig, explore_step, first_action
from dexter_drake.qlearning import rng_stream
from dexter_drake.sampled_world import Calibration, SampledWorld
from dexter_drake.scenario import Scenario


def run_trial_plain(scenario: Scenario, calibration: Calibration, config: ExplorerConfig,
                    model_config: ModelConfig, seed: int, trial: int, actions: int) -> dict:
    """One trial; returns per-step arrays (action, reward, change per model)."""
    world = SampledWorld(scenario, calibration, config.actions)
    models = [GaussianAffordanceModel(world.feature_dim(i),
                                      ModelConfig(model_config.prior, model_config.prior_weight,
                                                  model_config.magnitude, world.model_scale(i)))
              for i in range(len(config.actions))]
    state = first_action(config, rng_stream(seed, trial, 0, RNG_CHOICE))
    n = len(config.actions)
    reward_fn = config.make_reward()
    act = np.zeros(actions, np.int64)
    rew = np.zeros(actions)
    chg = np.zeros((actions, n))
    for k in range(actions):
        a = state.action
        out = world.outcome(k, a, seed, trial)
        raw, count, kw = math.nan, 0, {}
        if out.success:
            before = models[a].copy() if reward_fn.needs_models else None
            raw = models[a].update(out.features)
            count = models[a].count
            if before is not None:
                kw = {"before": before, "after": models[a].copy(),
                      "features": models[a].scale(out.features)}
        predicted = context_p = None  # only the surprise check in use is evaluated
        if config.surprise == "change":
            predicted = [m.predicted_change(out.context[i, :m.dim]) for i, m in enumerate(models)]
        if config.surprise == "likelihood":
            context_p = [m.context_p_value(out.context[i, :m.dim]) for i, m in enumerate(models)]
        state, rec = explore_step(state, config, success=out.success, raw_change=raw,
                                  defined=out.defined, rng=rng_stream(seed, trial, k + 1, RNG_CHOICE),
                                  model_count=count, predicted=predicted,
                                  context_p=context_p, reward_fn=reward_fn, **kw)
        act[k], rew[k], chg[k] = rec.action, rec.reward, rec.change
    return {"action": act, "reward": rew, "change": chg,
            "first_quiescence_execution": state.first_quiescence_execution.copy(),
            "first_quiescence_step": state.first_quiescence_step.copy(),
            "last_quiescence_execution": np.where(
                [p == 1 for p in state.predicates()], state.last_quiescence_execution, -1),
            "executions": state.executions.copy()}
