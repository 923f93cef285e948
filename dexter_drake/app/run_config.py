"""A run's configuration: the shipped experiments, the modes, the paper's figures, and
the checked inputs of one run (`prepare`), before anything runs or is written."""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

from dexter_drake.affordance import MAGNITUDES, PRIORS, ModelConfig
from dexter_drake.errors import ConfigError
from dexter_drake.exploration import NORMALISATIONS, Q_FORMS, QUIESCENCE_TESTS, SURPRISES, ExplorerConfig
from dexter_drake.intrinsic_reward import make_reward, reward_names
from dexter_drake.sampled_world import Calibration, SampledWorld, paper_calibration
from dexter_drake.scenario import Scenario, validate

EXPERIMENTS = ("table", "three-objects", "novel-surprise")
MODES = ("sampled", "physics", "paper")

#: Expected CPU seconds per action of a robot (physics-mode) trial of each shipped
#: experiment, from `make demo`'s robot trials (docs/results/physics_speed/demo_timing.json);
#: another scenario is taken to cost the most. Only the order in which the runner starts
#: trials depends on it (`Task.cost`: costliest first), never a result.
ROBOT_CPU_PER_ACTION_S = {"table": 1.25, "three-objects": 2.08, "novel-surprise": 2.25}


def robot_trial_cost(experiment: str, actions: int) -> float:
    """Expected CPU seconds of one robot trial of `actions` actions (`ROBOT_CPU_PER_ACTION_S`)."""
    return actions * ROBOT_CPU_PER_ACTION_S.get(experiment, max(ROBOT_CPU_PER_ACTION_S.values()))


#: The paper's reported figures (Hart 2009, Sec. IV-B), for comparison.
PAPER: dict[str, dict[str, Any]] = {
    "table": {"habituation_actions": [20, 30],
              "reachtouch_overtakes_searchtrack_after_actions": [5, 6],
              "source": "Fig. 3 and Sec. IV-B"},
    "three-objects": {"habituation_actions": [30, 40],
                      "actions_before_quiescence": {"REACHTOUCH(red)": 7, "REACHTOUCH(yellow)": 20,
                                                    "REACHTOUCH(blue)": 27},
                      "source": "Fig. 4 and Sec. IV-B"},
    "novel-surprise": {"blue_appears_after": 25, "red_displaced_after": 50,
                       "red_displacement_m": 0.25,
                       "reward_negligible_during_first_actions": [5, 10],
                       "blue_habituated_after_appearing_actions": 25,
                       "source": "Fig. 5 and Sec. IV-B"},
}


def explorer_config(scenario: Scenario, file: str = "<scenario>") -> tuple[ExplorerConfig, ModelConfig]:
    """The program and model parameters of a scenario; ConfigError naming the field."""
    ex = scenario.exploration
    if ex.reward not in reward_names():
        raise ConfigError(file, "exploration.reward", f"unknown reward {ex.reward!r}; known: {', '.join(reward_names())}")
    try:
        make_reward(ex.reward, ex.reward_options)
    except ValueError as e:
        raise ConfigError(file, "exploration.reward_options", str(e)) from None
    if ex.normalisation not in NORMALISATIONS:
        raise ConfigError(file, "exploration.normalisation", f"must be one of {', '.join(NORMALISATIONS)}")
    if ex.prior not in PRIORS:
        raise ConfigError(file, "exploration.prior", f"must be one of {', '.join(PRIORS)}")
    if ex.magnitude not in MAGNITUDES:
        raise ConfigError(file, "exploration.magnitude", f"must be one of {', '.join(MAGNITUDES)}")
    if ex.surprise not in SURPRISES:
        raise ConfigError(file, "exploration.surprise", f"must be one of {', '.join(SURPRISES)}")
    if not 0.0 < ex.surprise_alpha < 1.0:
        raise ConfigError(file, "exploration.surprise_alpha", f"must be in (0, 1), got {ex.surprise_alpha}")
    if ex.filter_time_constant < 0.0:
        raise ConfigError(file, "exploration.filter_time_constant", f"must be >= 0, got {ex.filter_time_constant}")
    if ex.quiescence_on not in ("normalised", "raw"):
        raise ConfigError(file, "exploration.quiescence_on", "must be 'normalised' or 'raw'")
    if not 0.0 <= ex.q_initial <= 1.0:
        raise ConfigError(file, "exploration.q_initial", f"must be in [0, 1], got {ex.q_initial}")
    if ex.q_form not in Q_FORMS:
        raise ConfigError(file, "exploration.q_form", f"must be one of {', '.join(Q_FORMS)}, got {ex.q_form!r}")
    if ex.hold < 1:
        raise ConfigError(file, "exploration.hold", f"must be >= 1, got {ex.hold}")
    if ex.quiescence_test not in QUIESCENCE_TESTS:
        raise ConfigError(file, "exploration.quiescence_test",
                          f"must be one of {', '.join(QUIESCENCE_TESTS)}, got {ex.quiescence_test[:40]!r}")
    if ex.quiescence_test == "sampling_noise":
        wanted = {"magnitude": "log_trace", "normalisation": "none", "prior": "replace",
                  "quiescence_on": "normalised"}
        for key, value in wanted.items():
            if getattr(ex, key) != value:
                raise ConfigError(file, "exploration.quiescence_test",
                                  f"'sampling_noise' needs {key} {value!r} (the spread it allows for is that of "
                                  f"the sample estimate's log-trace change), got {getattr(ex, key)!r}")
    if not scenario.behaviours:
        raise ConfigError(file, "behaviours", "a model exploration program needs at least one behaviour")
    config = ExplorerConfig(actions=tuple(b.replace(" ", "") for b in scenario.behaviours),
                            epsilon=ex.epsilon, rho=ex.rho, epsilon_m=ex.epsilon_m,
                            learning_rate=ex.learning_rate, discount=ex.discount,
                            normalisation=ex.normalisation, hold=ex.hold, reward=ex.reward,
                            reward_options=tuple(sorted(ex.reward_options.items())), q_form=ex.q_form,
                            surprise=ex.surprise, surprise_alpha=ex.surprise_alpha,
                            filter_time_constant=ex.filter_time_constant,
                            quiescence_on=ex.quiescence_on, q_initial=ex.q_initial,
                            quiescence_test=ex.quiescence_test, noise_z=ex.noise_z)
    return config, ModelConfig(prior=ex.prior, magnitude=ex.magnitude)


def apply_overrides(scenario: Scenario, overrides: Mapping[str, str], file: str = "--set") -> Scenario:
    """Returns a copy with `exploration` fields replaced from text (for ablations).

    Only the types are checked here; `prepare` passes the result through the
    scenario's own validation, naming `--set` as the source."""
    ex = scenario.exploration
    values = {}
    for key, text in overrides.items():
        fields = {f.name: f for f in dataclasses.fields(ex)}
        if key not in fields:
            raise ConfigError(file, f"exploration.{key[:40]}", f"unknown field (known: {', '.join(fields)})")
        kind = type(getattr(ex, key))
        try:
            if kind is bool:
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                values[key] = text.lower() in ("true", "1")
            else:
                values[key] = kind(text)
        except ValueError:
            raise ConfigError(file, f"exploration.{key}", f"expected a {kind.__name__}, got {text[:40]!r}") from None
    return dataclasses.replace(scenario, exploration=dataclasses.replace(ex, **values))


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """Everything one trial needs (picklable, for the worker processes)."""

    scenario: Scenario
    calibration: Calibration
    config: ExplorerConfig
    model_config: ModelConfig
    seed: int
    actions: int


#: Most step records one run may hold (trials x actions): its trials' records take 65 B a
#: step (three behaviours), so this bounds a run's per-step data near 1.6 GB.
MAX_RUN_STEPS = 25 * 10 ** 6


def check_run_size(trials: int, actions: int) -> None:
    """ConfigError unless 1 <= trials, 1 <= actions and trials * actions <= MAX_RUN_STEPS."""
    if trials < 1:
        raise ConfigError("--trials", "trials", f"must be >= 1, got {trials}")
    if actions < 1:
        raise ConfigError("--actions", "actions", f"must be >= 1, got {actions}")
    if trials * actions > MAX_RUN_STEPS:
        raise ConfigError("--trials", "trials", f"{trials} trials x {actions} actions is more than the "
                                                f"{MAX_RUN_STEPS} steps one run may hold (a resource limit)")


def check_mode(mode: str) -> None:
    """ConfigError unless `mode` is one of MODES."""
    if mode not in MODES:
        raise ConfigError("--mode", "mode", f"unknown mode {mode!r}; known: {', '.join(MODES)}")


@dataclasses.dataclass(frozen=True)
class Prepared:
    """A checked run, ready to execute: nothing has been written yet."""

    experiment: str
    spec: RunSpec
    names: tuple[str, ...]


def prepare(experiment: str, scenario: Scenario, file: str, seed: int, actions: int,
            calibration: Calibration | None = None, overrides: Mapping[str, str] | None = None) -> Prepared:
    """Checks a run's inputs (raises ConfigError) without writing anything."""
    if actions < 1:
        raise ConfigError("--actions", "actions", f"must be >= 1, got {actions}")
    config, model_config = explorer_config(scenario, file)
    if overrides:  # the file passed; whatever fails now came from the command line
        scenario = validate(apply_overrides(scenario, overrides), "--set")
        config, model_config = explorer_config(scenario, "--set")
    cal = calibration or paper_calibration()
    SampledWorld(scenario, cal, config.actions)  # every behaviour has its object
    spec = RunSpec(scenario, cal, config, model_config, int(seed), int(actions))
    return Prepared(experiment, spec, config.action_names)


def check_models_finite(prepared: Prepared, results) -> None:
    """ConfigError if any trial's models refused updates that would have made them
    non-finite (`affordance.fold_in`): such a run has no trustworthy summary."""
    for t, r in enumerate(results):
        rejected = r.get("rejected_updates")
        if rejected is not None and np.any(rejected > 0):
            i = int(np.argmax(rejected > 0))
            raise ConfigError(f"run {prepared.experiment}", f"models.{prepared.names[i]}",
                              f"trial {t}: {int(rejected[i])} updates would have made the model non-finite "
                              "(check the calibration's noise and model_scale, and the scenario's sizes)")
