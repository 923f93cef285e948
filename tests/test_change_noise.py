"""The sampling noise of a model's log-trace change (`change_noise`), and the quiescence test
that allows for it (`quiescence_test: sampling_noise`): analytic cases and bad values."""

import math

import numpy as np
import pytest
from scipy import stats

from dexter_drake.affordance import GaussianAffordanceModel, ModelConfig
from dexter_drake.app.run_config import explorer_config
from dexter_drake.change_noise import effective_dimension, log_trace_change_spread
from dexter_drake.errors import ConfigError
from dexter_drake.exploration import ExplorerConfig, explore_step, first_action, needs_models
from dexter_drake.predicate import Predicate
from dexter_drake.scenario import loads_scenario


def test_effective_dimension_counts_the_directions_that_carry_the_variance():
    assert effective_dimension(np.eye(5)) == pytest.approx(5.0)
    assert effective_dimension(7.0 * np.eye(3)) == pytest.approx(3.0)  # scale-free
    assert effective_dimension(np.diag([1.0, 1.0, 0.0, 0.0])) == pytest.approx(2.0)
    v = np.array([1.0, 2.0, -1.0])
    assert effective_dimension(np.outer(v, v)) == pytest.approx(1.0)  # rank one, any direction
    assert effective_dimension(np.diag([3.0, 1.0])) == pytest.approx(16.0 / 10.0)
    assert math.isnan(effective_dimension(np.zeros((2, 2))))


def test_the_spread_shrinks_like_one_over_n_and_is_infinite_before_two_data_estimates():
    assert log_trace_change_spread(2, 4.0) == math.inf
    assert log_trace_change_spread(12, 2.0) == pytest.approx(1.0 / 10.0)
    assert log_trace_change_spread(22, 2.0) == pytest.approx(log_trace_change_spread(12, 2.0) / 2)
    assert log_trace_change_spread(12, 8.0) == pytest.approx(0.5 / 10.0)
    assert log_trace_change_spread(12, math.nan) == log_trace_change_spread(12, 1.0)  # degenerate: largest


def _changes(cov: np.ndarray, n: int, reps: int, seed: int) -> np.ndarray:
    """The log-trace change of a replace-prior model at its n-th sample, over `reps` models."""
    rng = np.random.default_rng(seed)
    d = cov.shape[0]
    root = np.linalg.cholesky(cov)
    out = np.empty(reps)
    for r in range(reps):
        model = GaussianAffordanceModel(d, ModelConfig(prior="replace", magnitude="log_trace"))
        for x in rng.standard_normal((n, d)) @ root.T:
            out[r] = model.update(x)
    return out


def test_an_isotropic_models_change_follows_the_exact_f_law():
    """Isotropic Sigma: log(tr S_n / tr S_n-1) = log((n-2)/(n-1)) + log(1 + F / (n-2)),
    F ~ F(d, d (n-2)) (docs/interpretation.md); the model's own changes follow it."""
    d, n = 3, 12
    c = _changes(2.5 * np.eye(d), n, 600, seed=1)
    f = (n - 2) * (np.exp(c) * (n - 1) / (n - 2) - 1.0)
    assert stats.kstest(f, stats.f(d, d * (n - 2)).cdf).pvalue > 1e-3
    # a wrong numerator dimension is told apart, so the check can fail
    assert stats.kstest(f, stats.f(d + 3, d * (n - 2)).cdf).pvalue < 1e-3


@pytest.mark.parametrize("cov", [np.eye(4), np.diag([100.0, 100.0, 1.0, 1.0, 1.0, 1.0])])
def test_the_first_order_spread_matches_the_models_changes(cov):
    n = 60
    c = _changes(cov, n, 500, seed=2)
    expected = log_trace_change_spread(n, effective_dimension(cov))
    assert abs(np.mean(c)) < 0.2 * expected  # centred
    # 12 %: about four standard errors of a 500-model spread; the anisotropic case's spread with
    # d (6) in place of d_eff (2.04) would be off by a factor 1.7
    assert np.std(c) == pytest.approx(expected, rel=0.12)


def _model_with(count: int) -> GaussianAffordanceModel:
    """A 4-dimensional model of `count` samples with covariance I (d_eff 4), set directly."""
    scatter = (count - 1) * np.eye(4)
    return GaussianAffordanceModel(4, ModelConfig(prior="replace", magnitude="log_trace"), count,
                                   np.zeros(4), scatter)


def _predicate_after(config: ExplorerConfig, count: int, change: float, after=True) -> Predicate:
    state = first_action(config, np.random.default_rng(0))
    state.action = 0
    state, _ = explore_step(state, config, success=True, raw_change=change, defined=[True], model_count=count,
                            rng=np.random.default_rng(1), after=_model_with(count) if after else None)
    return Predicate(state.detectors[0][4])


def test_the_sampling_noise_test_waits_until_the_noise_allows_quiescence():
    """0.03 + 1.645 sqrt(2/4) / (n - 2) <= 0.1 first holds at n = 19 (n - 2 = 17)."""
    noise = ExplorerConfig(("A",), normalisation="none", filter_time_constant=0.0,
                           quiescence_test="sampling_noise", noise_z=1.645, epsilon_m=0.1)
    plain = ExplorerConfig(("A",), normalisation="none", filter_time_constant=0.0)
    assert _predicate_after(plain, 3, 0.03) == Predicate.QUIESCENT
    assert _predicate_after(noise, 18, 0.03) == Predicate.TRANSIENT
    assert _predicate_after(noise, 19, 0.03) == Predicate.QUIESCENT
    assert _predicate_after(noise, 1000, 0.2) == Predicate.TRANSIENT  # still above epsilon_m
    assert needs_models(noise) and not needs_models(plain)
    with pytest.raises(ValueError, match="after"):
        _predicate_after(noise, 19, 0.03, after=False)


def _scenario(exploration: str):
    text = ("objects: [{name: a, colour: red}]\nbehaviours: ['REACHTOUCH(red)']\n"
            f"exploration: {{{exploration}}}")
    return explorer_config(loads_scenario(text, "s.yaml"), "s.yaml")


def test_a_scenario_chooses_the_sampling_noise_test():
    config, _ = _scenario("quiescence_test: sampling_noise, noise_z: 2.0")
    assert config.quiescence_test == "sampling_noise" and config.noise_z == 2.0
    assert _scenario("")[0].quiescence_test == "threshold"  # the default is the paper's test


@pytest.mark.parametrize("exploration, field, reason", [
    ("quiescence_test: t_test", "exploration.quiescence_test", "must be one of"),
    ("quiescence_test: sampling_noise, magnitude: trace", "exploration.quiescence_test", "magnitude"),
    ("quiescence_test: sampling_noise, normalisation: running_max", "exploration.quiescence_test",
     "normalisation"),
    ("quiescence_test: sampling_noise, prior: pseudo", "exploration.quiescence_test", "prior"),
    ("noise_z: -1.0", "exploration.noise_z", ">= 0"),
    ("noise_z: .nan", "exploration.noise_z", "finite"),
    ("noise_z: 11.0", "exploration.noise_z", "<= 10"),
])
def test_bad_sampling_noise_options_name_the_field(exploration, field, reason):
    with pytest.raises(ConfigError) as info:
        _scenario(exploration)
    assert info.value.field == field and reason in info.value.reason


def test_the_explorer_config_refuses_bad_values():
    with pytest.raises(ValueError, match="quiescence_test"):
        ExplorerConfig(("A",), quiescence_test="t_test")
    with pytest.raises(ValueError, match="noise_z"):
        ExplorerConfig(("A",), normalisation="none", quiescence_test="sampling_noise", noise_z=math.nan)
    with pytest.raises(ValueError, match="normalisation"):
        ExplorerConfig(("A",), normalisation="running_max", quiescence_test="sampling_noise")
