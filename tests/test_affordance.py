"""Gaussian affordance models: estimates against numpy, the change-in-variance estimator on
analytic cases, numerical stability, and the memory file."""

import json

import numpy as np
import pytest

from dexter_drake.affordance import (GaussianAffordanceModel, ModelConfig, load_memory, save_memory,
                                     variance_magnitude)
from dexter_drake.errors import ConfigError


def _fit(data, **config):
    """A model with the trace magnitude unless told (the by-hand figures below are traces)."""
    dut = GaussianAffordanceModel(data.shape[1], ModelConfig(**{"magnitude": "trace", **config}))
    changes = [dut.update(x) for x in data]
    return dut, changes


def test_mean_and_covariance_equal_numpy_on_random_data():
    rng = np.random.default_rng(3)
    data = rng.normal(size=(40, 5)) @ rng.normal(size=(5, 5)) + rng.normal(size=5) * 10
    dut, _ = _fit(data)
    np.testing.assert_allclose(dut.mean(), data.mean(axis=0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(dut.covariance(), np.cov(data.T, ddof=1), rtol=1e-10, atol=1e-12)


def test_pseudo_prior_equals_pooling_with_the_unit_prior():
    rng = np.random.default_rng(4)
    data = rng.normal(size=(12, 3)) + [1.0, -2.0, 0.5]
    w = 2.0
    dut, _ = _fit(data, prior="pseudo", prior_weight=w)
    n, m = len(data), data.mean(axis=0)
    scatter = (data - m).T @ (data - m)
    pooled = (w * np.eye(3) + scatter + w * n / (w + n) * np.outer(m, m)) / (w + n)
    np.testing.assert_allclose(dut.mean(), n * m / (n + w), rtol=1e-12)
    np.testing.assert_allclose(dut.covariance(), pooled, rtol=1e-10)
    # Before any data the model is the prior: zero mean, unit variance.
    fresh = GaussianAffordanceModel(3, ModelConfig(prior="pseudo"))
    np.testing.assert_array_equal(fresh.mean(), np.zeros(3))
    np.testing.assert_array_equal(fresh.covariance(), np.eye(3))


def test_constant_data_drops_the_prior_then_never_changes():
    dut, changes = _fit(np.full((6, 4), 0.3))
    assert changes[0] == 0.0  # one sample: the unit prior still stands
    assert changes[1] == pytest.approx(-4.0)  # trace I = 4 -> 0
    assert changes[2:] == pytest.approx([0.0] * 4, abs=1e-15)


def test_two_point_data_by_hand():
    dut, changes = _fit(np.array([[0.0], [2.0]]))
    # unbiased variance of {0, 2} is 2: the magnitude goes 1 -> 2.
    assert dut.magnitude == pytest.approx(2.0)
    assert changes == pytest.approx([0.0, 1.0])


def test_stream_of_known_variance_converges_and_its_change_shrinks():
    rng = np.random.default_rng(5)
    sigma2 = np.array([0.5, 2.0, 4.0])
    data = rng.normal(size=(4000, 3)) * np.sqrt(sigma2)
    dut, changes = _fit(data)
    assert dut.magnitude == pytest.approx(sigma2.sum(), rel=0.08)
    # |Sigma-dot| of a stationary stream falls like 1/n.
    early, late = np.mean(np.abs(changes[10:60])), np.mean(np.abs(changes[-500:]))
    assert late < early / 20


def test_welford_is_stable_far_from_the_origin():
    rng = np.random.default_rng(6)
    data = 1e8 + rng.normal(scale=1e-3, size=(200, 2))
    dut, _ = _fit(data)
    np.testing.assert_allclose(np.diag(dut.covariance()), np.var(data - 1e8, axis=0, ddof=1), rtol=1e-4)
    naive = (data ** 2).mean(axis=0) - data.mean(axis=0) ** 2  # what raw sums would give
    assert np.max(np.abs(naive - 1e-6)) > 1e-3


def test_feature_scale_divides_each_dimension():
    dut = GaussianAffordanceModel(2, ModelConfig(feature_scale=(10.0, 0.1)))
    for x in ([0.0, 0.0], [10.0, 0.1]):
        dut.update(x)
    np.testing.assert_allclose(np.diag(dut.covariance()), [0.5, 0.5])


@pytest.mark.parametrize("kind, expected", [("trace", 6.0), ("frobenius", np.sqrt(1 + 4 + 9)),
                                            ("geometric", 6.0 ** (1 / 3)),
                                            ("std_sum", 1 + np.sqrt(2) + np.sqrt(3))])
def test_variance_magnitudes(kind, expected):
    assert variance_magnitude(np.diag([1.0, 2.0, 3.0]), kind) == pytest.approx(expected)


def test_nan_never_enters_and_prediction_leaves_the_model_alone():
    dut = GaussianAffordanceModel(2, ModelConfig(magnitude="trace"))
    dut.update([1.0, 2.0])
    with pytest.raises(ValueError, match="non-finite"):
        dut.update([np.nan, 0.0])
    before = dut.to_json()
    assert np.isnan(dut.predicted_change([np.nan, 1.0]))
    # {[1, 2], [3, 4]} has covariance diag(2, 2): trace I = 2 -> 4.
    assert dut.predicted_change([3.0, 4.0]) == pytest.approx(2.0)
    assert dut.to_json() == before


def test_context_p_value_flags_contexts_outside_the_model():
    rng = np.random.default_rng(9)
    dut, _ = _fit(rng.normal(size=(200, 2)) * 3.0)
    assert np.isnan(GaussianAffordanceModel(2).context_p_value([0.0, 0.0]))  # no estimate yet
    assert dut.context_p_value(dut.mean()) == pytest.approx(1.0)
    # 3 standard deviations out on one axis of a 2-D model (C + I = 10 I): d2 = 8.1.
    far = dut.mean() + [9.0, 0.0]
    from scipy.stats import chi2

    assert dut.context_p_value(far) == pytest.approx(chi2.sf(81.0 / (dut.covariance()[0, 0] + 1.0), 2),
                                                     rel=0.05)
    assert dut.context_p_value(dut.mean() + [40.0, 0.0]) < 1e-6



def test_chi2_survival_band_holds_on_either_side_as_computed():
    """Every d2 at or below `low` computes to a p-value >= alpha, every d2 at or above `high` to
    one below it: sampled densely up to each bound, the bounds' own neighbours included."""
    from scipy.special import chdtrc

    from dexter_drake.affordance import chi2_survival_band

    for dim in (1, 2, 5, 7, 12):
        for alpha in (1e-4, 0.01, 0.3, 0.9):
            low, high = chi2_survival_band(dim, alpha)
            assert 0.0 < low < high < low * 1.00001  # a narrow band about the quantile
            inside = np.concatenate([np.linspace(0.0, low, 2001), [np.nextafter(low, 0.0)]])
            beyond = np.concatenate([np.linspace(high, 3.0 * high, 2001), [np.nextafter(high, np.inf)]])
            assert (chdtrc(float(dim), inside) >= alpha).all()
            assert (chdtrc(float(dim), beyond) < alpha).all()
    assert chi2_survival_band(3, 0.0) == chi2_survival_band(3, 1.5) == (-np.inf, np.inf)


def test_context_surprise_is_below_alpha_exactly_when_the_p_value_is():
    """On contexts swept through the alpha quantile of random models (d2 from 0 to 4 times it,
    densest at the band), `context_surprise < alpha` equals `context_p_value < alpha`, NaN
    where the p-value is NaN, and is the p-value itself inside the band."""
    from scipy.special import chdtri

    from dexter_drake.affordance import chi2_survival_band

    rng = np.random.default_rng(12)
    alpha, where = 1e-4, []
    for dim in (5, 7):
        dut, _ = _fit(rng.normal(size=(6, dim)) * rng.uniform(0.5, 3.0, dim))
        inverse = np.linalg.inv(dut.covariance() + np.eye(dim))
        quantile = float(chdtri(float(dim), alpha))
        for _ in range(300):
            v = rng.normal(size=dim)
            unit = v / np.sqrt(v @ inverse @ v)  # d2 of mean + t unit is t^2
            ratio = rng.choice([rng.uniform(0.0, 4.0), 1.0 + rng.normal() * 2e-6])
            x = dut.mean() + np.sqrt(ratio * quantile) * unit
            p, q = dut.context_p_value(x), dut.context_surprise(x, alpha)
            assert (q < alpha) == (p < alpha)
            low, high = chi2_survival_band(dim, alpha)
            d2 = dut._context_distance(x, 1.0)
            where.append((d2 > low) + (d2 >= high))
            if low < d2 < high:
                assert q == p
    assert set(where) == {0, 1, 2}  # within, in and beyond the band, each met
    assert np.isnan(GaussianAffordanceModel(3).context_surprise([0.0, 0.0, 0.0], alpha))
    assert np.isnan(dut.context_surprise([np.nan] * 7, alpha))
def test_memory_round_trip_and_corrupt_files(tmp_path):
    rng = np.random.default_rng(7)
    model, _ = _fit(rng.normal(size=(9, 3)), magnitude="geometric")
    path = tmp_path / "memory.json"
    save_memory(path, {"REACHTOUCH(red)": model})
    dut = load_memory(path)["REACHTOUCH(red)"]
    np.testing.assert_allclose(dut.covariance(), model.covariance())
    assert dut.count == 9 and dut.config.magnitude == "geometric"
    assert dut.update([0.1, 0.2, 0.3]) == pytest.approx(model.copy().update([0.1, 0.2, 0.3]))

    data = json.loads(path.read_text())
    data["models"]["REACHTOUCH(red)"]["scatter"] = [[1.0, 2.0]]
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=r"models\.REACHTOUCH\(red\)\.scatter"):
        load_memory(path)
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_memory(path)


def test_trace_magnitude_in_python_floats_equals_numpys_trace_bit_for_bit():
    """The trace and log-trace magnitudes summed in Python floats from the scatter's diagonal
    give the bits of the general path (numpy's trace of the symmetrised covariance): random
    models of 1 to 9 features after a Welford step, values from 1e-9 to 1e300 (sums that
    overflow fall back to the general path in both), "replace" and "pseudo" priors."""
    import math

    from dexter_drake.affordance import _covariance, _fold_in, _magnitude, variance_magnitude

    rng = np.random.default_rng(11)
    checked = 0
    for case in range(600):
        d = int(rng.integers(1, 10))
        size = 10.0 ** rng.uniform(-9, 300 if case % 10 == 0 else 3)
        a = rng.normal(0, size, (d, d))
        with np.errstate(over="ignore", invalid="ignore"):
            folded = _fold_in(int(rng.integers(0, 60)), rng.normal(0, size, d), a @ a.T, rng.normal(0, size, d))
        if folded is None:
            continue
        checked += 1
        for prior in ("replace", "pseudo"):
            for kind in ("trace", "log_trace"):
                config = ModelConfig(prior=prior, magnitude=kind)
                with np.errstate(over="ignore", invalid="ignore"):
                    expected = variance_magnitude(_covariance(config, d, *folded), kind)
                value = _magnitude(config, d, *folded)
                assert value == expected or (math.isnan(value) and math.isnan(expected)), (case, prior, kind)
    assert checked > 400


def test_the_surprise_inverse_is_numpys_inverse_bit_for_bit():
    """The surprise check's (C + r I)^-1 is np.linalg.inv's, bit for bit (the same LAPACK call
    without its wrapper), on random covariances of 1 to 9 features; r = 0 with a singular C
    still raises numpy's error."""
    from dexter_drake.affordance import _inverse, _scaled_identity

    rng = np.random.default_rng(4)
    for case in range(300):
        d = int(rng.integers(1, 10))
        a = rng.normal(0, 10.0 ** rng.uniform(-4, 4), (d, int(rng.integers(1, 2 * d + 1))))
        covariance = a @ a.T / a.shape[1]
        regulariser = float(rng.choice([1.0, 0.5, 1e-3]))
        m = covariance + _scaled_identity(d, regulariser)
        assert _inverse(m, regulariser).tobytes() == np.linalg.inv(m).tobytes(), case
    with pytest.raises(np.linalg.LinAlgError):
        _inverse(np.zeros((3, 3)), 0.0)
