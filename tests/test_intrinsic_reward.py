"""The intrinsic-reward families: hand-computed values, their limits on a stationary Gaussian,
the scale (in)dependence behind r_aff's variance-proportional allocation, the unbiased
learning-progress estimator, and the reward plumbing through explore_step."""

import dataclasses
import math

import numpy as np
import pytest

from bench.plain_loop import run_trial_plain
from dexter_drake.affordance import GaussianAffordanceModel, ModelConfig
from dexter_drake.exploration import ExplorerConfig, action_values, explore_step, initial_explorer_state
from dexter_drake.intrinsic_reward import (FAMILIES, RewardInput, gaussian_entropy_change, gaussian_kl,
                                           make_reward, reward_names, windowed_progress)
from dexter_drake.app.run_config import prepare
from dexter_drake.diagrams.sampled_exploration import run_trial
from dexter_drake.qlearning import rng_stream
from dexter_drake.scenario import resolve_scenario


def _model(samples, dim=1):
    m = GaussianAffordanceModel(dim, ModelConfig(prior="replace"))
    for x in samples:
        m.update(np.atleast_1d(x))
    return m


def _input(before, after, x, executions=1, errors=(), rho=0.05):
    err = float(np.sum((np.atleast_1d(x) - before.mean()) ** 2))
    return RewardInput(0, False, True, 0.0, 0.0, rho, np.atleast_1d(np.asarray(x, float)), before, after,
                       executions, tuple(errors), err)


def test_every_family_is_registered_and_checks_its_options():
    assert set(FAMILIES) <= set(reward_names())
    for name in FAMILIES:
        assert make_reward(name).name == name
    assert make_reward("count", {"beta": 2.0}).beta == 2.0
    assert make_reward("learning_progress", {"window": 6}).window == 6
    with pytest.raises(ValueError, match="beta"):
        make_reward("count", {"beta": -1.0})
    with pytest.raises(ValueError, match="window"):
        make_reward("learning_progress", {"window": 1})
    with pytest.raises(ValueError, match="regulariser"):
        make_reward("entropy_change", {"beta": 1.0})


def test_hand_computed_values_on_a_one_dimensional_model():
    # Samples 0 then 2: before (n = 1, "replace") is N(0, 1); after (n = 2) is N(1, 2).
    before, after = _model([0.0]), _model([0.0, 2.0])
    x = _input(before, after, [2.0], executions=4)
    assert gaussian_entropy_change(before, after, 0.0) == pytest.approx(0.5 * math.log(2.0))
    assert gaussian_entropy_change(before, after, 1.0) == pytest.approx(0.5 * math.log(3.0 / 2.0))
    # KL(N(1, 2) || N(0, 1)) = 1/2 (2 + 1 - 1 + ln 1/2).
    assert gaussian_kl(after, before, 0.0) == pytest.approx(0.5 * (2.0 - math.log(2.0)))
    assert make_reward("entropy_change", {"regulariser": 0.0})(x) == pytest.approx(
        0.5 * math.log(2.0) - 0.05)
    assert make_reward("information_gain", {"regulariser": 0.0})(x) == pytest.approx(
        0.5 * (2.0 - math.log(2.0)) - 0.05)
    assert make_reward("prediction_error")(x) == pytest.approx(4.0 - 0.05)  # (2 - 0)^2
    assert make_reward("count", {"beta": 2.0})(x) == pytest.approx(2.0 / math.sqrt(4) - 0.05)
    lp = make_reward("learning_progress", {"window": 4})
    # errors 9, 8, 6 and this update's (2 - 0)^2 = 4: mean(9, 8) - mean(6, 4).
    assert lp(_input(before, after, [2.0], errors=(9.0, 8.0, 6.0))) == pytest.approx(3.5 - 0.05)
    assert windowed_progress([9.0, 8.0, 6.0, 4.0], 4) == pytest.approx(8.5 - 5.0)
    assert windowed_progress([9.0, 8.0, 6.0, 4.0, 1.0], 4) == pytest.approx(7.0 - 2.5)
    assert windowed_progress([3.0], 10) == 0.0


def test_no_model_change_earns_only_the_cost_and_noop_is_free():
    before, after = _model([0.0]), _model([0.0, 2.0])
    failed = RewardInput(0, False, False, 0.0, math.nan, 0.05, None, before, before, 3)
    noop = RewardInput(1, True, False, 0.0, 0.0, 0.05)
    for name in FAMILIES:
        dut = make_reward(name)
        assert dut(noop) == 0.0, name
        if name != "count":  # a visit bonus rewards the visit, successful or not
            assert dut(failed) == pytest.approx(-0.05), name
    assert make_reward("count")(failed) == pytest.approx(1.0 / math.sqrt(3) - 0.05)
    del after


def _stream(sigma, n, seed, dim=1):
    """The interests of updates 3..n of one model on N(0, sigma^2 I) samples (same draws per seed)."""
    z = np.random.default_rng(seed).standard_normal((n, dim))
    m = GaussianAffordanceModel(dim, ModelConfig(prior="replace", magnitude="trace"))  # r_aff on the trace
    out = {k: [] for k in ("r_aff", "entropy", "kl", "error")}
    for k in range(n):
        before = m.copy()
        x = sigma * z[k]
        change = m.update(x)
        if k >= 2:
            out["r_aff"].append(abs(change))
            out["entropy"].append(abs(gaussian_entropy_change(before, m, 0.0)))
            out["kl"].append(gaussian_kl(m, before, 0.0))
            out["error"].append(float(np.sum((x - before.mean()) ** 2)))
    return {k: np.asarray(v) for k, v in out.items()}


def test_limits_on_a_stationary_gaussian():
    runs = [_stream(2.0, 200, seed) for seed in range(300)]

    def mean_at(key, n):  # update number n (1-based) averaged over seeds
        return float(np.mean([r[key][n - 3] for r in runs]))

    # r_aff's |change of the sample variance| and the entropy change fall as 1/n.
    for key in ("r_aff", "entropy"):
        ratio = mean_at(key, 160) / mean_at(key, 40)
        assert 0.15 < ratio < 0.4, (key, ratio)
    # Bayesian surprise between successive estimates falls as 1/n^2.
    assert mean_at("kl", 160) / mean_at("kl", 40) < 1.0 / 9.0
    # The prediction error does not vanish: it tends to the noise, sigma^2 (1 + 1/(n - 1)).
    late = np.mean([r["error"][100:].mean() for r in runs])
    assert late == pytest.approx(4.0 * (1.0 + 1.0 / 150.0), rel=0.05)
    # The count bonus is exactly beta / sqrt(n).
    dut = make_reward("count", {"beta": 3.0})
    assert dut.interest(RewardInput(0, False, True, 0, 0, 0, executions=100)) == pytest.approx(0.3)


def test_r_aff_is_proportional_to_variance_and_the_entropy_change_is_scale_free():
    # Same standard draws, sigma 1 against sigma 5 (the one-dimensional check).
    for seed in range(5):
        small, large = _stream(1.0, 60, seed), _stream(5.0, 60, seed)
        np.testing.assert_allclose(large["r_aff"], 25.0 * small["r_aff"], rtol=1e-9)
        np.testing.assert_allclose(large["entropy"], small["entropy"], rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(large["kl"], small["kl"], rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(large["error"], 25.0 * small["error"], rtol=1e-9)


def test_learning_progress_has_no_noise_floor_on_a_stationary_process():
    """explauto's |mean(first half) - mean(second half)| is biased upwards by noise; ours is not."""
    rng = np.random.default_rng(7)
    window, draws = 10, 20000
    errors = rng.normal(5.0, 2.0, (draws, window))  # a stationary process of prediction errors
    ours = np.array([windowed_progress(e, window) for e in errors])
    biased = np.abs(errors[:, :5].mean(axis=1) - errors[:, 5:].mean(axis=1))
    se = ours.std() / math.sqrt(draws)
    assert abs(ours.mean()) < 4.0 * se  # zero expectation
    # The biased estimator's floor is sqrt(2/pi) * sigma * sqrt(2/5) = 1.01 here.
    assert biased.mean() == pytest.approx(math.sqrt(2 / math.pi) * 2.0 * math.sqrt(2 / 5), rel=0.03)
    assert biased.mean() > 50.0 * se
    # On a learnable process (errors that fall) it is positive.
    falling = 5.0 + 10.0 / np.arange(1, window + 1)
    assert windowed_progress(falling, window) > 0.5


def _step(state, config, action, *, before=None, after=None, features=None):
    state = state.copy()
    state.action = action
    updated = before is not None
    return explore_step(state, config, success=updated,
                        raw_change=(after.magnitude - before.magnitude) if updated else math.nan,
                        defined=(True,), rng=rng_stream(0, 0, state.step + 1, 1),
                        model_count=after.count if updated else 0, before=before, after=after,
                        features=features)


def test_explore_step_normalises_a_family_by_its_running_max_and_keeps_the_errors():
    config = ExplorerConfig(("A",), epsilon=0.0, reward="prediction_error")  # min_samples 2
    dut = initial_explorer_state(config)
    models = [_model([])]
    for x in ([2.0], [0.0], [4.0]):
        models.append(models[-1].copy())
        models[-1].update(x)
    # 1st update: the prior predicts nothing (no error, 0). 2nd: (0 - 2)^2 = 4, a prior-to-data
    # step (2 samples): capped at 1, sets no scale. 3rd: (4 - 1)^2 = 9 sets the scale: 9 / 9.
    expected = [0.0, 1.0, 1.0]
    for k, (x, want) in enumerate(zip(([2.0], [0.0], [4.0]), expected)):
        dut, rec = _step(dut, config, 0, before=models[k], after=models[k + 1], features=x)
        assert rec.reward == pytest.approx(want - 0.05), k
    assert dut.errors[0] == pytest.approx((4.0, 9.0)) and dut.reward_scale == 9.0
    dut, rec = _step(dut, config, 1)  # NOOP: free, no error recorded
    assert rec.reward == 0.0 and len(dut.errors[0]) == 2
    # A smaller error after a larger one is divided by the larger.
    nxt = models[-1].copy()
    nxt.update([models[-1].mean()[0] + 1.0])
    dut, rec = _step(dut, config, 0, before=models[-1], after=nxt, features=nxt.scale([2.0 + 1.0]))
    assert rec.reward == pytest.approx(1.0 / 9.0 - 0.05)


@pytest.mark.parametrize("name", ["entropy_change", "learning_progress"])
def test_the_diagram_passes_the_models_to_a_family_that_reads_them(name):
    """The memories' `model` ports reach the explorer: the Diagram equals the plain loop."""
    spec = prepare("three-objects", resolve_scenario("three-objects"), "three-objects", 0, 40).spec
    config = dataclasses.replace(spec.config, reward=name)
    a = run_trial(spec.scenario, spec.calibration, config, spec.model_config, 2, 0, 40)
    plain = run_trial_plain(spec.scenario, spec.calibration, config, spec.model_config, 2, 0, 40)
    np.testing.assert_array_equal(a.action, plain["action"])
    np.testing.assert_array_equal(a.reward, plain["reward"])
    r_aff = run_trial(spec.scenario, spec.calibration, spec.config, spec.model_config, 2, 0, 40)
    assert not np.array_equal(a.reward, r_aff.reward)  # the family is really in use


def test_the_factored_program_sums_one_table_per_predicate_and_moves_each_by_its_share():
    config = ExplorerConfig(("A", "B"), epsilon=0.0, q_form="factored", q_initial=0.2,
                            normalisation="none", learning_rate=0.5, discount=0.0)
    dut = initial_explorer_state(config)
    assert dut.q.q("0:X")[0] == pytest.approx(0.1)  # q_initial split over the 2 components
    before = dut.state_key  # "XX"
    dut = dut.copy()
    dut.action = 0
    dut, rec = explore_step(dut, config, success=True, raw_change=0.5, defined=(True, True),
                            rng=rng_stream(0, 0, 1, 1), model_count=1)
    # Q(XX, A) was 0.2; reward 0.5 - 0.05 = 0.45; delta 0.25, each component +0.5 * 0.25 / 2.
    assert dut.q.q(f"0:{before[0]}")[0] == pytest.approx(0.1 + 0.0625)
    assert dut.q.q(f"1:{before[1]}")[0] == pytest.approx(0.1 + 0.0625)
    # A state never met as a whole still has the values its parts learned.
    assert action_values(dut.q, "X0", config)[0] == pytest.approx(0.1 + 0.0625 + 0.1)
    with pytest.raises(ValueError, match="q_form"):
        ExplorerConfig(("A",), q_form="deep")
