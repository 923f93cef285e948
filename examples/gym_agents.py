"""Two agents that are not the project's own, run through the Gymnasium environment.

A uniform random agent and a UCB1 bandit over the actions (Auer, Cesa-Bianchi &
Fischer 2002: play each arm once, then the arm maximising mean reward +
sqrt(2 ln t / n_arm)) explore `three-objects` (and `noisy-tv` where that
scenario ships) with the intrinsic reward, beside the project's own program
(`ProgramAgent`, epsilon-greedy Q-learning over predicates) for reference. The
figure shows each agent's engagement per object: the share of its actions
spent on behaviours of that object, per step, averaged over episodes (trials).

    .venv/bin/python examples/gym_agents.py --episodes 10 --out out/gym_agents

Writes OUT/engagement.png and OUT/engagement.json (atomically). Needs the
`[gym]` extra.
"""

from __future__ import annotations

import argparse
import io
import math
import sys
from pathlib import Path

import gymnasium
import numpy as np

from dexter_drake.app.gym import ENV_ID, ProgramAgent
from dexter_drake.atomic_io import write_bytes, write_json
from dexter_drake.scenario import SHIPPED, parse_behaviour


class RandomAgent:
    """Uniform over the actions (NOOP included)."""

    name = "uniform random"

    def __init__(self, n_actions: int, rng: np.random.Generator):
        self.n, self.rng = n_actions, rng

    def act(self) -> int:
        return int(self.rng.integers(self.n))

    def observe(self, action: int, reward: float) -> None:
        pass


class UCB1Agent:
    """UCB1 over the actions, on the intrinsic reward (a non-stationary bandit to it)."""

    name = "UCB1"

    def __init__(self, n_actions: int, rng: np.random.Generator):
        self.counts = np.zeros(n_actions)
        self.means = np.zeros(n_actions)

    def act(self) -> int:
        untried = np.flatnonzero(self.counts == 0)
        if untried.size:
            return int(untried[0])
        t = self.counts.sum()
        return int(np.argmax(self.means + np.sqrt(2.0 * math.log(t) / self.counts)))

    def observe(self, action: int, reward: float) -> None:
        self.counts[action] += 1
        self.means[action] += (reward - self.means[action]) / self.counts[action]


def objects_of(names: tuple[str, ...]) -> list[str]:
    """The object (colour) each action engages; NOOP engages none."""
    return [parse_behaviour(n)[1] if n != "NOOP" else "NOOP" for n in names]


def run_agent(env, kind: str, episodes: int, seed: int) -> np.ndarray:
    """(episodes, actions) action indices of one agent kind, trial k in episode k."""
    u = env.unwrapped
    out = np.zeros((episodes, u.actions_per_episode), np.int64)
    for k in range(episodes):
        env.reset(seed=seed, options={"trial": k})
        rng = np.random.default_rng([seed, k])
        agent = (ProgramAgent(u.config, seed, k) if kind == "program"
                 else {"random": RandomAgent, "ucb1": UCB1Agent}[kind](env.action_space.n, rng))
        for step in range(u.actions_per_episode):
            a = agent.act()
            _, reward, _, _, info = env.step(a)
            if kind == "program":
                agent.observe(info)
            else:
                agent.observe(a, reward)
            out[k, step] = a
    return out


def engagement(actions: np.ndarray, names: tuple[str, ...], window: int) -> dict[str, np.ndarray]:
    """Per object, the share of actions on it at each step (mean over episodes, then a
    centred moving average over `window` steps)."""
    objects = objects_of(names)
    kernel = np.ones(window) / window
    out = {}
    for obj in dict.fromkeys(objects):
        on = np.isin(actions, [i for i, o in enumerate(objects) if o == obj]).mean(axis=0)
        out[obj] = np.convolve(np.pad(on, (window // 2, window - 1 - window // 2), mode="edge"), kernel, "valid")
    return out


def plot(results: dict) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(results)
    agents = list(next(iter(results.values())))
    fig, axes = plt.subplots(len(scenarios), len(agents), figsize=(4 * len(agents), 3 * len(scenarios)),
                             squeeze=False, sharey=True)
    for i, sc in enumerate(scenarios):
        for j, agent in enumerate(agents):
            ax = axes[i][j]
            for obj, share in results[sc][agent].items():
                ax.plot(np.arange(1, len(share) + 1), share, label=obj,
                        color=obj if obj != "NOOP" else "grey")
            ax.set_title(f"{sc}: {agent}", fontsize=9)
            ax.set_xlabel("action")
            if j == 0:
                ax.set_ylabel("share of actions")
            ax.set_ylim(0, 1)
        axes[i][-1].legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10, help="episodes (trials) per agent")
    parser.add_argument("--actions", type=int, default=100, help="actions per episode")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--world", default="sampled", choices=("sampled", "physics"))
    parser.add_argument("--window", type=int, default=9, help="moving-average window, actions")
    parser.add_argument("--out", type=Path, default=Path("out/gym_agents"))
    args = parser.parse_args(argv)
    scenarios = ["three-objects"] + (["noisy-tv"] if "noisy-tv" in SHIPPED else [])
    agents = {"uniform random": "random", "UCB1": "ucb1", "program (reference)": "program"}
    results, summary = {}, {}
    for sc in scenarios:
        env = gymnasium.make(ENV_ID, scenario=sc, world=args.world, actions_per_episode=args.actions)
        names = env.unwrapped.action_names
        results[sc], summary[sc] = {}, {}
        for label, kind in agents.items():
            acts = run_agent(env, kind, args.episodes, args.seed)
            results[sc][label] = engagement(acts, names, args.window)
            objects = objects_of(names)
            summary[sc][label] = {obj: round(float(np.isin(acts, [i for i, o in enumerate(objects) if o == obj]).mean()), 4)
                                  for obj in dict.fromkeys(objects)}
            print(f"{sc:>14} {label:>20}: " + ", ".join(f"{o} {v:.2f}" for o, v in summary[sc][label].items()))
        env.close()
    write_bytes(args.out / "engagement.png", plot(results))
    write_json(args.out / "engagement.json", {"episodes": args.episodes, "actions": args.actions,
                                              "seed": args.seed, "world": args.world,
                                              "share_of_actions": summary})
    print(f"wrote {args.out / 'engagement.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
