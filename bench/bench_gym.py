"""Benchmark of issue 17: steps per second of `dexter_drake/Exploration-v0` in each world.

Rows:
* sampled world, three-objects: environment steps per second (uniform random
  actions, 100-action episodes), and the same Diagram run by `run_trial`
  (the explorer choosing; `reproduce`'s loop) for the ratio: what the
  Gymnasium step (one AdvanceTo and the reads per action) costs;
* robot world, three-objects and table: steps per second and simulated seconds
  per step over a short episode (build included in neither).

Wall times on a shared machine vary; the numbers are what this run measured.
"""

from __future__ import annotations

import time

import gymnasium
import numpy as np

from dexter_drake.app.gym import ENV_ID


def _steps_per_second(env, episodes: int, seed: int = 0) -> tuple[float, float]:
    """(steps/s, simulated s per step) over `episodes` episodes of uniform random actions."""
    rng = np.random.default_rng(seed)
    steps, wall, sim = 0, 0.0, 0.0
    for k in range(episodes):
        env.reset(seed=seed, options={"trial": k})
        truncated = False
        while not truncated:
            a = int(rng.integers(env.action_space.n))
            start = time.perf_counter()
            _, _, _, truncated, info = env.step(a)
            wall += time.perf_counter() - start
            sim += info["simulated_seconds"]
            steps += 1
    return steps / wall, sim / steps


def run(quick: bool) -> list[dict]:
    from dexter_drake.diagrams.sampled_exploration import run_trial

    rows = []
    episodes = 3 if quick else 10
    env = gymnasium.make(ENV_ID, scenario="three-objects", actions_per_episode=100)
    rate, _ = _steps_per_second(env, episodes)
    s = env.unwrapped.run_spec
    start = time.perf_counter()
    for t in range(episodes):
        run_trial(s.scenario, s.calibration, s.config, s.model_config, 0, t, 100)
    reference = episodes * 100 / (time.perf_counter() - start)
    rows.append({"name": "sampled world, three-objects: env steps/s", "value": rate, "unit": "steps/s",
                 "baseline": reference, "ratio": rate / reference})
    physics_actions = 3 if quick else 6
    for scenario in ("table", "three-objects"):
        env = gymnasium.make(ENV_ID, scenario=scenario, world="physics", actions_per_episode=physics_actions)
        env.reset(seed=0)  # builds the Diagram outside the timing
        rate, sim = _steps_per_second(env, 1)
        rows.append({"name": f"robot world, {scenario}: env steps/s ({physics_actions} random actions)",
                     "value": rate, "unit": "steps/s"})
        rows.append({"name": f"robot world, {scenario}: simulated s per step", "value": sim, "unit": "s"})
    return rows
