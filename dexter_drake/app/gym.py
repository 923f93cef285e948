"""The model exploration program as a Gymnasium environment (`dexter_drake/Exploration-v0`).

Hart's model exploration program is an MDP whose actions are closed-loop
behaviours that run until their predicates quiesce (paper, Sec. III-A). This
environment hands the choice of action to an outside agent and keeps the rest
of the program: each `step(action)` runs one behaviour (or NOOP) to its end in
the project's own exploration Diagram (`diagrams/sampled_exploration.py` or, on
the simulated robot, `diagrams/exploration.py`), built with `agent_action`: the
agent's action enters the explorer's `agent_action` input instead of its
epsilon-greedy choice, while the affordance memories learn from the outcome and
the explorer evaluates it (intrinsic reward, predicates, normaliser), exactly as
in `reproduce`. Drake's `pydrake.gym.DrakeGymEnv` advances a fixed time per step;
a behaviour here takes as long as it takes.

Episodes and seeds: `reset(seed=s)` starts trial 0 of the run with seed s; each
later `reset()` without a seed starts that run's next trial (1, 2, ...), and
`options={"trial": t}` picks trial t. Every random draw is keyed by (seed,
trial, step), so the same seed and actions give the same episode bit for bit,
and trial t of seed s meets the world that `reproduce --seed s` meets in its
trial t.

Requires the optional extra `[gym]` (`pip install -e ".[gym]"`); importing this
module registers the id with Gymnasium's registry. Nothing in the core imports it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from dexter_drake.app.run_config import RunSpec, prepare
from dexter_drake.errors import ConfigError
from dexter_drake.exploration import (RNG_CHOICE, ExplorerConfig, StepRecord, explore_step,
                                      first_action, needs_models)
from dexter_drake.intrinsic_reward import reward_names
from dexter_drake.predicate import Predicate
from dexter_drake.qlearning import rng_stream
from dexter_drake.sampled_world import ActionOutcome, load_calibration
from dexter_drake.scenario import SHIPPED, resolve_scenario, shipped_scenario_path
from dexter_drake.systems.affordance_memory import (REPORT_CHANGE, REPORT_CONTEXT_P,
                                                    REPORT_CONTEXT_P_DEFINED, REPORT_COUNT,
                                                    REPORT_PREDICTED, REPORT_PREDICTED_DEFINED,
                                                    REPORT_UPDATED)
from dexter_drake.systems.sampled_world import EXPLORER_OFFSET

ENV_ID = "dexter_drake/Exploration-v0"
WORLDS = ("sampled", "physics")
OBSERVATIONS = ("predicates", "predicates+features")
#: Columns of a model's feature row (REACHTOUCH's 7; SEARCHTRACK's 5 are padded).
FEATURE_COLUMNS = 7
#: Predicate value -> observation symbol: X=-2 -> 0, "-"=-1 -> 1, 0 -> 2, 1 -> 3.
_SYMBOL_OFFSET = -int(Predicate.UNKNOWN)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def outcome_record(outcome: ActionOutcome) -> dict:
    """The world's outcome as plain data (NaN -> None), as in `physics_outcomes.json`."""
    return {"request_id": int(outcome.request_id), "action": int(outcome.action),
            "success": bool(outcome.success), "features": [float(x) for x in outcome.features],
            "defined": [bool(d) for d in outcome.defined],
            "context": [[_finite(x) for x in row] for row in np.asarray(outcome.context)]}


@dataclasses.dataclass
class _Step:
    """What one executed action left in the Diagram: the explorer's record, the
    world's outcome, the memories' reports and the simulated time it took (s)."""

    record: StepRecord
    outcome: ActionOutcome
    reports: np.ndarray
    sim_seconds: float


class _World:
    """One exploration Diagram with the agent's action as input, and its Simulator.

    Subclasses build the Diagram and run one action to its end; both read the
    explorer's record, the world's outcome and the memories' reports from the
    same Context the Simulator advances.
    """

    def __init__(self, spec: RunSpec):
        self.spec = spec
        self.built = None
        self._key: tuple[int, int] | None = None

    def _build(self, seed: int, trial: int):
        raise NotImplementedError

    def _outcome(self) -> ActionOutcome:
        raise NotImplementedError

    def reset(self, seed: int, trial: int) -> None:
        """A fresh Context of the (seed, trial) Diagram (built once per key)."""
        if self._key != (seed, trial):
            self.built = self._build(seed, trial)
            self._key = (seed, trial)
        self.simulator = Simulator(self.built.diagram)
        self.context = self.simulator.get_mutable_context()
        self._input = self.built.diagram.GetInputPort("agent_action")
        self._input.FixValue(self.context, [-1.0])
        self._explorer_context = self.built.explorer.GetMyContextFromRoot(self.context)
        self.steps = 0

    def run(self, action: int) -> _Step:
        raise NotImplementedError

    def _read(self, sim_seconds: float) -> _Step:
        record = self.built.explorer.record(self._explorer_context)
        if record is None or record.step != self.steps:
            raise RuntimeError(f"action {self.steps} left no step record (got {record})")
        self.steps += 1
        reports = np.array([m.GetOutputPort("report").Eval(m.GetMyContextFromRoot(self.context))
                            for m in self.built.memories])
        return _Step(record, self._outcome(), reports, sim_seconds)

    def perceived(self) -> ActionOutcome:
        """The world's latest outcome (before any action: what it perceives then)."""
        return self._outcome()


class _SampledWorld(_World):
    """The sampled world (`diagrams/sampled_exploration.py`): one action per period."""

    def _build(self, seed: int, trial: int):
        from dexter_drake.diagrams.sampled_exploration import build_sampled_exploration

        s = self.spec
        return build_sampled_exploration(s.scenario, s.calibration, s.config, s.model_config, seed, trial,
                                         agent_action=True)

    def reset(self, seed: int, trial: int) -> None:
        super().reset(seed, trial)
        self._outcome_port = self.built.world.get_output_port()
        self._world_context = self.built.world.GetMyContextFromRoot(self.context)
        self.simulator.Initialize()

    def _outcome(self) -> ActionOutcome:
        return self._outcome_port.Eval(self._world_context)

    def run(self, action: int) -> _Step:
        period = self.built.period
        self._input.FixValue(self.context, [float(action)])
        # The world answers at k*period, the memories learn, the explorer decides at
        # k*period + EXPLORER_OFFSET: stop just after it (as `run_trial` does).
        self.simulator.AdvanceTo(self.steps * period + EXPLORER_OFFSET + 0.125 * period)
        return self._read(period)


class _PhysicsWorld(_World):
    """The simulated robot (`diagrams/exploration.py`): a behaviour runs as a schema on
    the MultibodyPlant until the physics ends it; the scenario director places the scene."""

    def __init__(self, spec: RunSpec, meshcat=None):
        super().__init__(spec)
        self.meshcat = meshcat

    def _build(self, seed: int, trial: int):
        from dexter_drake.diagrams.exploration import build_exploration

        s = self.spec
        if self.meshcat is not None:
            self.meshcat.Delete()
        return build_exploration(s.scenario, s.calibration, s.config, s.model_config, seed, trial,
                                 meshcat=self.meshcat, agent_action=True)

    def reset(self, seed: int, trial: int) -> None:
        super().reset(seed, trial)
        # In Meshcat a person watches: real time; otherwise as fast as it goes.
        self.simulator.set_target_realtime_rate(1.0 if self.meshcat is not None else 0.0)
        self._world_context = self.built.world.GetMyContextFromRoot(self.context)
        self._director_context = self.built.director.GetMyContextFromRoot(self.context)
        self.built.director.apply(self.context, 0)
        self.simulator.set_monitor(self._monitor)
        self.simulator.Initialize()
        p = self.built.world.params
        self._per_action = max(p.limit(s) for s in self.built.behaviours.schemas) + p.settle + p.noop_duration + 1.0

    def _monitor(self, root_context):
        """Stops at the step's record, or when the director has a scene to apply."""
        record = self.built.explorer.record(self._explorer_context)
        if record is not None and record.step == self.steps:
            return EventStatus.ReachedTermination(self.built.diagram, "action done")
        if self.built.director.pending_in(self._director_context) is not None:
            return EventStatus.ReachedTermination(self.built.diagram, "scene change")
        return EventStatus.DidNothing()

    def _outcome(self) -> ActionOutcome:
        return self.built.world.world_state(self._world_context).outcome

    def run(self, action: int) -> _Step:
        self._input.FixValue(self.context, [float(action)])
        start = self.context.get_time()
        limit = start + self._per_action
        while True:
            record = self.built.explorer.record(self._explorer_context)
            if record is not None and record.step == self.steps:
                break
            if self.built.director.pending(self.context) is not None:
                self.built.director.apply(self.context)
            elif self.context.get_time() >= limit - 1e-9:
                raise RuntimeError(f"action {self.steps} did not end in {self._per_action:.0f} s simulated")
            self.simulator.AdvanceTo(limit)
        return self._read(self.context.get_time() - start)

    def left_image(self) -> np.ndarray:
        """The left head camera's colour image of the scene now, (height, width, 3) uint8."""
        unit = self.built.station.diagram.GetSubsystemByName("left_camera")
        sensor = unit.GetSubsystemByName("rgbd_sensor")
        image = sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(self.context))
        return np.array(image.data[:, :, :3], dtype=np.uint8)


class ExplorationEnv(gymnasium.Env):
    """A model exploration program whose actions an outside agent chooses.

    Args:
        scenario: a shipped scenario name ("table", "three-objects",
            "novel-surprise", ...) or a scenario YAML file.
        world: "sampled" (the paper's sampled simulator; fast) or "physics"
            (the simulated robot: schemas on the MultibodyPlant, features from
            rendered cameras, MMI from contact; seconds per action).
        reward: a registered intrinsic reward (`intrinsic_reward.reward_names`);
            None: the scenario's (`exploration.reward`, default r_aff).
        actions_per_episode: actions before the episode truncates (the paper's 100).
        observation: "predicates": the model predicates, MultiDiscrete([4] * n)
            with X -> 0, "-" -> 1, 0 -> 2, 1 -> 3; "predicates+features": a Dict
            of those, the features each model's behaviour perceives now
            ((n, 7), 0 where undefined) and their mask (1: defined).
        calibration: a calibration YAML file for the sampled world (default:
            the paper's); on the robot only its model scales are used.
        render_mode: "ansi" (one text line); on the robot also "rgb_array" (the
            left camera's image) and "human" (the scene in Meshcat).

    The actions are the scenario's behaviours, then NOOP (Discrete(n + 1));
    `action_names` names them. `info` after a step: `behaviour`, `action`,
    `step`, `mmi_success` (the world's MMI signal), `model_updated` (its model
    learned from it), `variance_change` (normalised |Sigma-dot| per model, what
    r_aff sees), `raw_variance_change` (the acted model's, model units),
    `model_count`, `defined`, the memories' `predicted_change` and
    `context_p` with their `*_defined` masks (the "surprise" inputs),
    `simulated_seconds` and `outcome` (the world's outcome record). No NaN
    leaves the environment.
    """

    metadata = {"render_modes": ["ansi", "rgb_array", "human"], "render_fps": 4}

    def __init__(self, scenario: str = "three-objects", world: str = "sampled", reward: str | None = None,
                 actions_per_episode: int = 100, observation: str = "predicates",
                 calibration: str | None = None, render_mode: str | None = None):
        if world not in WORLDS:
            raise ConfigError(ENV_ID, "world", f"unknown world {world!r}; known: {', '.join(WORLDS)}")
        if observation not in OBSERVATIONS:
            raise ConfigError(ENV_ID, "observation",
                              f"unknown observation {observation!r}; known: {', '.join(OBSERVATIONS)}")
        if isinstance(actions_per_episode, bool) or not isinstance(actions_per_episode, (int, np.integer)) \
                or actions_per_episode < 1:
            raise ConfigError(ENV_ID, "actions_per_episode", f"must be an integer >= 1, got {actions_per_episode!r}")
        if reward is not None and reward not in reward_names():
            raise ConfigError(ENV_ID, "reward", f"unknown intrinsic reward {reward!r}; known: {', '.join(reward_names())}")
        modes = ["ansi"] + (["rgb_array", "human"] if world == "physics" else [])
        if render_mode is not None and render_mode not in modes:
            raise ConfigError(ENV_ID, "render_mode",
                              f"{render_mode!r} is not available in the {world} world; available: {', '.join(modes)}")
        self.metadata = {**type(self).metadata, "render_modes": modes}
        self.render_mode = render_mode
        self.world_name = world
        self.observation_kind = observation
        self.actions_per_episode = int(actions_per_episode)
        loaded = resolve_scenario(scenario)
        file = str(shipped_scenario_path(scenario)) if str(scenario) in SHIPPED else str(scenario)
        overrides = {"reward": reward} if reward is not None else None
        cal = load_calibration(calibration) if calibration else None
        self.run_spec: RunSpec = prepare(loaded.name, loaded, file, 0, self.actions_per_episode, cal,
                                         overrides).spec
        self.config: ExplorerConfig = self.run_spec.config
        self.action_names = self.config.action_names
        n = len(self.config.actions)
        self.action_space = spaces.Discrete(n + 1)
        predicates = spaces.MultiDiscrete([4] * n)
        if observation == "predicates":
            self.observation_space = predicates
        else:
            self.observation_space = spaces.Dict({
                "predicates": predicates,
                "features": spaces.Box(-np.inf, np.inf, (n, FEATURE_COLUMNS), np.float64),
                "mask": spaces.MultiBinary((n, FEATURE_COLUMNS))})
        meshcat = None
        if render_mode == "human":
            from pydrake.geometry import StartMeshcat

            meshcat = StartMeshcat()
        self.meshcat = meshcat
        self._world: _World = _PhysicsWorld(self.run_spec, meshcat) if world == "physics" else _SampledWorld(self.run_spec)
        self.run_seed: int | None = None
        self.trial = 0
        self._last: _Step | None = None
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"trial"})
        if unknown:
            raise ConfigError(ENV_ID, f"reset options.{unknown[0]}", "unknown option (known: trial)")
        if seed is not None:
            self.run_seed, self.trial = int(seed), 0
        elif self.run_seed is None:
            self.run_seed, self.trial = int(self.np_random.integers(0, 2**31 - 1)), 0
        else:
            self.trial += 1
        if "trial" in options:
            t = options["trial"]
            if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or t < 0:
                raise ConfigError(ENV_ID, "reset options.trial", f"must be an integer >= 0, got {t!r}")
            self.trial = int(t)
        self._world.reset(self.run_seed, self.trial)
        self._last = None
        self._done = False
        return self._observation(), {"seed": self.run_seed, "trial": self.trial}

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode is over (or never began): call reset()")
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        a = int(action)
        s = self._world.run(a)
        if s.record.action != a:
            raise RuntimeError(f"the world ran action {s.record.action}, not {a}")
        self._last = s
        truncated = self._world.steps >= self.actions_per_episode
        self._done = truncated
        return self._observation(), float(s.record.reward), False, truncated, self._info(s)

    def _observation(self):
        n = len(self.config.actions)
        if self._last is None:
            preds = np.full(n, int(Predicate.UNKNOWN), np.int64)
        else:
            preds = np.asarray(self._last.record.predicates, np.int64)
        symbols = preds + _SYMBOL_OFFSET
        if self.observation_kind == "predicates":
            return symbols
        context = np.full((n, FEATURE_COLUMNS), np.nan)
        seen = np.asarray(self._world.perceived().context, float)
        if seen.shape == context.shape:
            context = seen
        mask = np.isfinite(context)
        return {"predicates": symbols, "features": np.where(mask, context, 0.0),
                "mask": mask.astype(np.int8)}

    def _info(self, s: _Step) -> dict:
        a, r = s.record.action, s.reports
        acted = r[a] if a < len(r) else None
        updated = bool(s.record.success)
        defined = (np.asarray(s.outcome.defined, bool) if len(s.outcome.defined) == len(r)
                   else np.ones(len(r), bool))
        return {"behaviour": self.action_names[a], "action": int(a), "step": int(s.record.step),
                "mmi_success": bool(s.outcome.success), "model_updated": updated,
                "variance_change": np.asarray(s.record.change, float).copy(),
                "raw_variance_change": float(acted[REPORT_CHANGE]) if updated else 0.0,
                "model_count": int(acted[REPORT_COUNT]) if acted is not None else 0,
                "defined": defined,
                "predicted_change": r[:, REPORT_PREDICTED].copy(),
                "predicted_defined": r[:, REPORT_PREDICTED_DEFINED] > 0.5,
                "context_p": r[:, REPORT_CONTEXT_P].copy(),
                "context_p_defined": r[:, REPORT_CONTEXT_P_DEFINED] > 0.5,
                "simulated_seconds": float(s.sim_seconds),
                "outcome": outcome_record(s.outcome)}

    def render(self):
        if self.render_mode == "ansi":
            if self._last is None:
                return f"trial {self.trial}: no action yet"
            rec = self._last.record
            return (f"trial {self.trial} step {rec.step}: {self.action_names[rec.action]} "
                    f"success={int(rec.success)} reward={rec.reward:+.4f} predicates={_symbols(rec.predicates)}")
        if self.render_mode == "rgb_array":
            return self._world.left_image()
        if self.render_mode == "human":
            self._world.built.diagram.ForcedPublish(self._world.context)
        return None

    def close(self):
        self._done = True


def _symbols(predicates) -> str:
    from dexter_drake.predicate import state_symbol

    return state_symbol([Predicate(int(p)) for p in predicates])


class ProgramAgent:
    """The project's own model exploration program (epsilon-greedy Q-learning,
    `exploration.explore_step`) as an agent outside the environment.

    Rewards that read the affordance models themselves (`needs_models`) are
    refused: `info` carries the memories' reports, not their models.
    It draws its choices from the streams the ModelExplorer draws from
    (rng_stream(seed, trial, step, RNG_CHOICE)), so run through the
    environment it takes the actions `reproduce` takes and its records equal
    `reproduce`'s for the same seed and trial.
    """

    def __init__(self, config: ExplorerConfig, seed: int, trial: int):
        self.config, self.seed, self.trial = config, int(seed), int(trial)
        self._reward = config.make_reward()
        if needs_models(config, self._reward):
            raise ValueError(f"ProgramAgent cannot evaluate the reward {config.reward!r} with quiescence test "
                             f"{config.quiescence_test!r}: it reads the affordance models, which the "
                             "environment's info does not carry")
        self.state = first_action(config, rng_stream(seed, trial, 0, RNG_CHOICE))
        self.records: list[StepRecord] = []

    def act(self) -> int:
        return int(self.state.action)

    def observe(self, info: dict) -> StepRecord:
        """Evaluates the last action from the environment's `info` (as the explorer does)."""
        success = bool(info["model_updated"])
        nan = np.nan
        self.state, record = explore_step(
            self.state, self.config, success=success,
            raw_change=info["raw_variance_change"] if success else nan,
            defined=list(info["defined"]), rng=rng_stream(self.seed, self.trial, self.state.step + 1, RNG_CHOICE),
            model_count=info["model_count"],
            predicted=np.where(info["predicted_defined"], info["predicted_change"], nan),
            context_p=np.where(info["context_p_defined"], info["context_p"], nan), reward_fn=self._reward)
        self.records.append(record)
        return record


gymnasium.register(id=ENV_ID, entry_point="dexter_drake.app.gym:ExplorationEnv")
