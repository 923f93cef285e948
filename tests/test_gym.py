"""The Gymnasium environment (`dexter_drake/Exploration-v0`, dexter_drake/app/gym.py):
Gymnasium's own checker on both worlds, seeded episodes, and the project's program
run through it reproducing `reproduce`'s per-step records."""

from __future__ import annotations

import ast
import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from dexter_drake.app import gym as G  # noqa: E402
from dexter_drake.app.reproduce import explore, reproduce  # noqa: E402
from dexter_drake.app.run_config import EXPERIMENTS  # noqa: E402
from dexter_drake.errors import ConfigError  # noqa: E402
from dexter_drake.intrinsic_reward import register_reward  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _make(**kwargs):
    return gymnasium.make(G.ENV_ID, **kwargs)


def _checked(env) -> list[str]:
    """Runs check_env; returns its warnings but the infinite feature bounds (features
    are unbounded by nature: positions, velocities, volumes in their units)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    return [str(w.message) for w in caught if "infinity" not in str(w.message)]


def test_registered_under_the_documented_id():
    spec = gymnasium.spec(G.ENV_ID)
    assert spec.entry_point == "dexter_drake.app.gym:ExplorationEnv"
    assert G.ENV_ID in (ROOT / "README.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("observation", G.OBSERVATIONS)
def test_check_env_passes_on_the_sampled_world(observation):
    env = _make(scenario="three-objects", observation=observation, actions_per_episode=5, render_mode="ansi")
    assert _checked(env) == []


def _episode(env, actions, **reset):
    obs, info = env.reset(**reset)
    steps = [(obs, None, False, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        steps.append((obs, r, trunc, info))
    return steps


def _same(x, y) -> bool:
    """Exact equality of nested observations / infos (bit for bit for floats)."""
    if isinstance(x, dict):
        return x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x)
    if isinstance(x, (list, tuple)):
        return len(x) == len(y) and all(_same(a, b) for a, b in zip(x, y))
    if isinstance(x, np.ndarray):
        return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
    return type(x) is type(y) and x == y


def test_seeded_reset_gives_bit_identical_episodes_and_seeds_matter():
    env = _make(scenario="novel-surprise", observation="predicates+features", actions_per_episode=40)
    actions = np.random.default_rng(0).integers(0, env.action_space.n, 40)
    first = _episode(env, actions, seed=5)
    again = _episode(env, actions, seed=5)
    assert _same(first, again)
    # reset() without a seed starts the run's next trial, as options={"trial": 1} does.
    nxt = _episode(env, actions)
    assert env.unwrapped.trial == 1
    assert _same(nxt, _episode(env, actions, seed=5, options={"trial": 1}))
    other = _episode(env, actions, seed=6)
    assert not _same([s[0]["features"] for s in first], [s[0]["features"] for s in other])
    assert not _same([s[0]["features"] for s in first], [s[0]["features"] for s in nxt])


@pytest.mark.parametrize("scenario, reward", [("three-objects", None), ("novel-surprise", None),
                                              ("table", None), ("noisy-tv", "count")])
def test_the_programs_own_agent_reproduces_reproduces_records(scenario, reward, tmp_path):
    """The project's Q-learning program, run as an outside agent through the environment,
    takes the actions and earns the rewards of `reproduce`'s trials (same seed, trial)."""
    seed, trials = 11, (0, 2)
    run = reproduce if scenario in EXPERIMENTS else explore  # explore: any other shipped scenario
    run([scenario] if scenario in EXPERIMENTS else scenario, trials=max(trials) + 1, actions=100, seed=seed,
        out=tmp_path, show_progress=False, overrides={"reward": reward} if reward else None)
    ref = np.load(tmp_path / scenario / "trials.npz")
    env = _make(scenario=scenario, actions_per_episode=100, reward=reward)
    for trial in trials:
        env.reset(seed=seed, options={"trial": trial})
        agent = G.ProgramAgent(env.unwrapped.config, seed, trial)
        rewards = []
        for _ in range(100):
            _, r, _, truncated, info = env.step(agent.act())
            agent.observe(info)
            rewards.append(r)
        assert truncated
        recs = agent.records
        assert np.array_equal(ref["action"][trial], [r.action for r in recs])
        assert np.array_equal(ref["success"][trial], [r.success for r in recs])
        assert np.array_equal(ref["reward"][trial], [r.reward for r in recs])
        assert np.array_equal(ref["reward"][trial], rewards)  # the environment's reward is the program's
        assert np.array_equal(ref["change"][trial], [r.change for r in recs])
        assert np.array_equal(ref["predicates"][trial], [r.predicates for r in recs])
        assert len(set(ref["action"][trial])) > 1  # the program explored, not one action throughout


def test_features_observation_is_nan_free_with_a_mask_for_undefined_models():
    env = _make(scenario="novel-surprise", observation="predicates+features", actions_per_episode=60)
    obs, _ = env.reset(seed=2)
    masked_rows = defined_rows = 0
    for _ in range(60):
        obs, _, _, _, info = env.step(env.action_space.sample())
        context = np.array([[np.nan if x is None else x for x in row] for row in info["outcome"]["context"]])
        assert np.all(np.isfinite(obs["features"]))
        assert np.array_equal(obs["mask"], np.isfinite(context).astype(np.int8))
        assert np.array_equal(obs["features"][obs["mask"] == 1], context[np.isfinite(context)])
        assert np.all(obs["features"][obs["mask"] == 0] == 0.0)
        masked_rows += int(np.sum(obs["mask"].sum(axis=1) == 0))
        defined_rows += int(np.sum(obs["mask"].sum(axis=1) > 0))
        # "-" (symbol 1) exactly where a behaviour has no stimulus.
        assert np.array_equal(obs["predicates"] == 1, ~info["defined"])
    assert masked_rows > 0 and defined_rows > 0  # the blue ball is absent, then present


def test_truncates_after_actions_per_episode_and_then_asks_for_reset():
    env = G.ExplorationEnv(scenario="table", actions_per_episode=3)
    env.reset(seed=0)
    flags = [env.step(env.config.noop)[3] for _ in range(3)]
    assert flags == [False, False, True]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_step_info_names_the_behaviour_and_its_outcome():
    env = G.ExplorationEnv(scenario="table", actions_per_episode=5)
    env.reset(seed=1)
    _, r, _, _, info = env.step(0)
    assert info["behaviour"] == "SEARCHTRACK(green)" and info["step"] == 0
    assert info["outcome"]["action"] == 0 and info["outcome"]["request_id"] == 0
    assert info["simulated_seconds"] > 0
    _, r, _, _, info = env.step(env.config.noop)
    assert info["behaviour"] == "NOOP" and r == 0.0 and not info["model_updated"]


def test_any_registered_intrinsic_reward_can_be_chosen():
    register_reward("test_gym_constant", lambda config: _Constant())
    env = G.ExplorationEnv(scenario="table", reward="test_gym_constant", actions_per_episode=4)
    env.reset(seed=0)
    assert [env.step(a)[1] for a in (0, 1, 2)] == [0.25, 0.25, 0.25]
    with pytest.raises(ConfigError, match="reward: unknown intrinsic reward 'no_such_reward'"):
        G.ExplorationEnv(reward="no_such_reward")
    # A family that reads the models runs in the environment (its explorer reads them) ...
    env = G.ExplorationEnv(scenario="three-objects", reward="information_gain", actions_per_episode=4)
    env.reset(seed=0)
    assert all(np.isfinite(env.step(a)[1]) for a in (0, 1, 2))
    # ... but the program as an outside agent cannot rebuild it from `info`.
    with pytest.raises(ValueError, match="reads the affordance models"):
        G.ProgramAgent(env.config, 0, 0)


class _Constant:
    name = "test_gym_constant"

    def __call__(self, x) -> float:
        return 0.25


@pytest.mark.parametrize("kwargs, field", [
    ({"world": "moon"}, "world"), ({"observation": "pixels"}, "observation"),
    ({"actions_per_episode": 0}, "actions_per_episode"),
    ({"render_mode": "rgb_array"}, "render_mode"),  # the sampled world has no camera
])
def test_bad_options_name_the_option(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        G.ExplorationEnv(**kwargs)


def test_the_core_never_imports_gymnasium():
    """Only the application's gym module imports gymnasium (optional extra [gym])."""
    offenders = []
    for folder in ("dexter_drake", "dexter_drake/app", "systems", "diagrams"):
        for path in sorted((ROOT / folder).glob("*.py")):
            if path == ROOT / "dexter_drake/app/gym.py":
                continue
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                         else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                if any(n == "gymnasium" or n.startswith("gymnasium.") or n == "dexter_drake.app.gym"
                       for n in names):
                    offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []


_SEARCHTRACK_ONLY = """
name: table-searchtrack
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
behaviours: ["SEARCHTRACK(green)"]
"""


@pytest.mark.physics
@pytest.mark.render
def test_check_env_passes_on_the_robot_world(tmp_path):
    """check_env on the simulated robot, with a short episode of the quicker behaviour
    (SEARCHTRACK, about 3 s simulated): reset/step determinism, every render mode."""
    scenario = tmp_path / "table_searchtrack.yaml"
    scenario.write_text(_SEARCHTRACK_ONLY, encoding="utf-8")
    env = _make(scenario=str(scenario), world="physics", actions_per_episode=2, render_mode="rgb_array",
                observation="predicates+features")
    assert _checked(env) == []
    env.reset(seed=4)
    image = env.render()
    cam = env.unwrapped.run_spec.scenario.cameras
    assert image.shape == (cam.height, cam.width, 3) and image.dtype == np.uint8 and image.std() > 0
    obs, r, _, _, info = env.step(0)
    assert info["behaviour"] == "SEARCHTRACK(green)" and info["simulated_seconds"] > 0.5
    assert info["outcome"]["request_id"] == 0 and info["mmi_success"] == info["outcome"]["success"]
    assert obs["mask"].sum() > 0  # the table is perceived after the action


def test_the_explorer_requests_the_agents_action_and_none_without_one():
    """ModelExplorer(agent_action=True): `action_request` carries the agent's action; no
    input, NaN or an index outside the actions requests -1, which no world runs."""
    from dexter_drake.exploration import ExplorerConfig
    from dexter_drake.systems.explorer import ModelExplorer

    config = ExplorerConfig(actions=("SEARCHTRACK(green)", "REACHTOUCH(green)"))
    dut = ModelExplorer(config, seed=0, trial=0, agent_action=True)
    context = dut.CreateDefaultContext()
    request = dut.GetOutputPort("action_request")
    assert request.Eval(context)[1] == -1  # unconnected
    for given, wanted in ((2.0, 2), (0.0, 0), (np.nan, -1), (3.0, -1), (-1.0, -1)):
        dut.GetInputPort("agent_action").FixValue(context, [given])
        assert list(request.Eval(context)) == [0, wanted]
    own = ModelExplorer(config, seed=0, trial=0)
    assert not own.HasInputPort("agent_action")


def _example():
    import importlib.util

    spec = importlib.util.spec_from_file_location("gym_agents", ROOT / "examples" / "gym_agents.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_ucb1_tries_every_arm_once_then_follows_mean_plus_bonus():
    ucb = _example().UCB1Agent(3, np.random.default_rng(0))
    for arm, reward in zip((0, 1, 2), (0.1, 0.9, 0.1)):
        assert ucb.act() == arm
        ucb.observe(arm, reward)
    assert ucb.act() == 1  # equal bonuses, best mean
    for _ in range(50):
        ucb.observe(1, 0.0)  # arm 1 turns out poor: its mean falls, the others' bonus grows
    assert ucb.act() in (0, 2)


def test_the_agents_example_writes_engagement_shares(tmp_path):
    import json

    assert _example().main(["--episodes", "1", "--actions", "12", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "engagement.png").stat().st_size > 0
    shares = json.loads((tmp_path / "engagement.json").read_text())["share_of_actions"]["three-objects"]
    assert set(shares) == {"uniform random", "UCB1", "program (reference)"}
    for per_object in shares.values():
        assert set(per_object) == {"red", "yellow", "blue", "NOOP"}
        assert abs(sum(per_object.values()) - 1.0) < 1e-3
