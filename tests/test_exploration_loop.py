"""The plain loop (the claims' fast path) equals the Drake Diagram step for step, and its
quiescence-event records agree with the trial's own counts."""

import numpy as np
import pytest

from dexter_drake.app.run_config import explorer_config
from dexter_drake.exploration_loop import QUIESCENCE_FIELDS, run_trial_plain
from dexter_drake.sampled_world import paper_calibration
from dexter_drake.scenario import resolve_scenario


@pytest.mark.parametrize("experiment, seed, trial, overrides", [
    ("three-objects", 0, 0, {}), ("three-objects", 7, 3, {}), ("novel-surprise", 2, 1, {}), ("table", 5, 2, {}),
    ("novel-surprise", 4, 0, {"surprise": "change"}),
    ("three-objects", 6, 2, {"surprise": "none", "normalisation": "running_max_data"}),
    ("three-objects", 8, 1, {"normalisation": "per_model"}), ("novel-surprise", 9, 0, {"magnitude": "log_trace"}),
    # every reward family (what `dexter-drake compare` runs in the plain loop), on a paper
    # experiment and on a trap scenario, and r_aff under the paper's trace reading
    *[(experiment, seed, 1, {"reward": family})
      for family, seed in (("entropy_change", 3), ("information_gain", 4), ("learning_progress", 5),
                           ("prediction_error", 6), ("count", 7))
      for experiment in ("three-objects", "noisy-tv")],
    ("unreachable", 1, 2, {"reward": "count"}), ("drifting", 2, 0, {"reward": "learning_progress"}),
    ("many-objects", 3, 0, {"reward": "entropy_change"}), ("noisy-tv", 4, 1, {"magnitude": "trace"}),
    # the quiescence test that reads the models (a low noise_z, so models quiesce in 40 actions)
    ("three-objects", 10, 0, {"quiescence_test": "sampling_noise", "noise_z": "0.5"})])
def test_plain_loop_equals_the_diagram_step_for_step(experiment, seed, trial, overrides):
    from dexter_drake.app.run_config import apply_overrides
    from dexter_drake.diagrams.sampled_exploration import run_trial

    scenario = apply_overrides(resolve_scenario(experiment), overrides)
    config, model_config = explorer_config(scenario)
    cal = paper_calibration()
    actions = 60 if experiment == "novel-surprise" else 40
    diagram = run_trial(scenario, cal, config, model_config, seed, trial, actions)
    plain = run_trial_plain(scenario, cal, config, model_config, seed, trial, actions)
    for key in ("action", "success", "reward", "change", "predicates", "first_quiescence_execution",
                "first_quiescence_step", "settled_quiescence_execution", "executions"):
        np.testing.assert_array_equal(getattr(diagram, key), plain[key], err_msg=key)


def test_quiescence_events_agree_with_the_first_quiescence_counts():
    scenario = resolve_scenario("three-objects")
    config, model_config = explorer_config(scenario)
    col = {f: i for i, f in enumerate(QUIESCENCE_FIELDS)}
    seen = 0
    for trial in range(4):
        r = run_trial_plain(scenario, paper_calibration(), config, model_config, 1, trial, 100)
        e = r["quiescence_events"]
        for m in range(3):
            mine = e[e[:, col["model"]] == m]
            if r["first_quiescence_execution"][m] < 0:
                assert len(mine) == 0
                continue
            seen += 1
            assert mine[0, col["executions"]] == r["first_quiescence_execution"][m]
            assert mine[0, col["step"]] == r["first_quiescence_step"][m]
            assert np.all(mine[:, col["count"]] >= config.min_samples)
            assert np.all((mine[:, col["by_other"]] == 0) | (mine[:, col["own_change"]] > config.epsilon_m))
    assert seen >= 8


def test_no_shared_normaliser_no_quiescence_by_it():
    from dexter_drake.app.run_config import apply_overrides

    scenario = apply_overrides(resolve_scenario("three-objects"), {"normalisation": "none",
                                                                   "magnitude": "log_trace"})
    config, model_config = explorer_config(scenario)
    by_other = QUIESCENCE_FIELDS.index("by_other")
    events = [run_trial_plain(scenario, paper_calibration(), config, model_config, 2, t, 60)["quiescence_events"]
              for t in range(3)]
    assert sum(len(e) for e in events) > 0 and all(np.all(e[:, by_other] == 0) for e in events)
