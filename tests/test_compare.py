"""`dexter-drake compare`: option checks, Holm's correction by hand, the vectorised metrics
against summary.json's definitions, the resampling tests, and a small run's records."""

import json

import numpy as np
import pytest

from dexter_drake.app import compare as C
from dexter_drake.app.cli import main
from dexter_drake.app.metrics import habituation_step, overtake_step
from dexter_drake.errors import ConfigError


def test_options_are_checked_naming_the_option():
    assert C.parse_seeds("0-3") == (0, 1, 2, 3) and C.parse_seeds("5") == (5,)
    assert C.parse_seeds("1,4-5") == (1, 4, 5)
    for bad in ("3-1", "a", "-2", "1,1"):
        with pytest.raises(ConfigError) as info:
            C.parse_seeds(bad)
        assert info.value.file == "--seeds"
    assert C.parse_rewards("count,r_aff") == ("r_aff", "count")  # the baseline first
    assert C.parse_rewards("all")[0] == "r_aff" and len(C.parse_rewards("all")) == 6
    with pytest.raises(ConfigError, match="no_such"):
        C.parse_rewards("r_aff,no_such")
    assert C.parse_experiments("all") == C.COMPARE_EXPERIMENTS and "noisy-tv" in C.COMPARE_EXPERIMENTS
    with pytest.raises(ConfigError, match="--experiment"):
        C.parse_experiments("kitchen")


def test_the_command_line_exits_2_on_bad_options(capsys):
    assert main(["compare", "--seeds", "9-2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--seeds" in err and "Traceback" not in err


def test_holm_by_hand():
    # sorted 0.01, 0.03, 0.04, 0.5 -> 4 x 0.01, 3 x 0.03, max(2 x 0.04, 0.09), 0.5
    got = C.holm([0.01, 0.04, 0.03, 0.5, float("nan")])
    np.testing.assert_allclose(got[:4], [0.04, 0.09, 0.09, 0.5])
    assert np.isnan(got[4])


def test_vectorised_metrics_equal_the_summary_definitions():
    rng = np.random.default_rng(0)
    for _ in range(500):
        c = rng.random((1, 30)) * 0.1
        if rng.random() < 0.3:
            c[0, -1] = 0.2  # never habituates
        want = habituation_step(c[0])
        assert C._first_stay_below(c, 0.05, 30)[0] == (30 if want is None else want)
        a, b = rng.random((1, 30)), rng.random((1, 30))
        want = overtake_step(a[0], b[0])
        assert C._first_overtake(a, b, 30)[0] == (30 if want is None else want)


def test_intervals_and_permutation_tests_can_tell_apart_and_not():
    rng = np.random.default_rng(1)
    mean = lambda m: m[:, 0]  # noqa: E731
    a = C.Metric(rng.normal(0.0, 1.0, (60, 1)), mean)
    b = C.Metric(rng.normal(0.0, 1.0, (60, 1)), mean)
    far = C.Metric(rng.normal(1.5, 1.0, (60, 1)), mean)
    lo, hi = C.interval(a)
    assert lo < a.value() < hi and hi - lo == pytest.approx(2 * 1.96 / np.sqrt(60), rel=0.3)
    assert C.permutation_p(a, far) < 0.01
    assert C.permutation_p(a, b) > 0.05
    # A ratio metric with no defined trial is undefined, not a number.
    none = C.Metric(np.zeros((5, 2)), C._ratio)
    assert np.isnan(none.value()) and np.isnan(C.interval(none)[0])


def test_a_small_comparison_writes_records_table_and_figures(tmp_path):
    assert main(["compare", "--rewards", "r_aff,count", "--experiment", "unreachable", "--seeds", "0-1",
                 "--trials", "2", "--actions", "60", "--out", str(tmp_path), "--quiet"]) == 0
    data = json.loads((tmp_path / "compare.json").read_text())
    recs = data["records"]
    keys = {"reward", "experiment", "metric", "estimate", "ci_low", "ci_high", "seeds"}
    assert all(keys <= set(r) for r in recs)
    metrics = {r["metric"] for r in recs}
    assert {"trap_share_1_50", "trap_share_51_100", "trap_reward_last20", "habituation_step"} <= metrics
    share = {r["reward"]: r for r in recs if r["metric"] == "trap_share_1_50"}
    assert share["r_aff"]["seeds"] == [0, 1] and share["count"]["p_vs_r_aff"] is not None
    assert share["r_aff"]["p_vs_r_aff"] is None
    assert 0.0 <= share["count"]["estimate"] <= 1.0
    assert (tmp_path / "fig_unreachable.png").read_bytes()[:4] == b"\x89PNG"
    assert "| trap_share_1_50 |" in (tmp_path / "compare.md").read_text()
