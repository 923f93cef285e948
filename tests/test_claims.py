"""The claims registry and its statistics: Holm by hand, tests that detect a planted effect and
not a null one, intervals that cover, the verdict rule, and claims measured on made-up trials."""

import math

import numpy as np
import pytest

from dexter_drake.claims import CLAIMS, Trials, claim, habituation_step, overtake_step
from dexter_drake.claims_stats import (bootstrap_interval, evaluate, holm, measure, one_sided_p,
                                       paper_in_interval, verdict)

ISSUE_IDS = ("table.habituation", "table.switch", "three.habituation", "three.order", "three.engagement",
             "novel.early_habituation", "novel.novelty", "novel.blue_habituation", "novel.surprise")


def test_registry_holds_every_claim_of_the_issue_once():
    ids = [c.id for c in CLAIMS]
    assert len(ids) == len(set(ids))
    for i in ISSUE_IDS:
        assert claim(i).text
    assert [claim(f"three.counts.{c}").paper for c in ("red", "yellow", "blue")] == [7.0, 20.0, 27.0]
    assert claim("table.habituation").paper_range() == (20.0, 30.0)
    with pytest.raises(KeyError, match="table.habituation"):
        claim("table.nothing")


def test_holm_on_hand_computed_p_values():
    # sorted: 0.005 (x4 = 0.02), 0.01 (x3 = 0.03), 0.03 (x2 = 0.06), 0.04 (x1 = 0.04 -> 0.06, monotone)
    got = holm([0.01, 0.04, 0.03, None, 0.005])
    assert got[3] is None
    np.testing.assert_allclose([got[0], got[1], got[2], got[4]], [0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == [1.0, 1.0]


def test_one_sided_test_detects_a_planted_effect_and_not_a_null_one():
    rng = np.random.default_rng(1)
    planted = [one_sided_p(rng.normal(1.0, 1.0, 20)) for _ in range(20)]
    null = [one_sided_p(rng.normal(0.0, 1.0, 20)) for _ in range(200)]
    wrong_way = [one_sided_p(rng.normal(-1.0, 1.0, 20)) for _ in range(20)]
    assert max(planted) < 0.01
    assert 0.0 < np.mean(np.array(null) < 0.05) < 0.1  # the level holds under the null
    assert min(wrong_way) > 0.5
    assert one_sided_p([0.0, 0.0, np.nan]) == 1.0
    assert one_sided_p(np.ones(10)) == pytest.approx(0.5 ** 10)  # exact: every sign positive


def test_bootstrap_interval_covers_the_mean_at_about_its_level():
    rng = np.random.default_rng(2)
    cover = 0
    for _ in range(60):
        lo, hi = bootstrap_interval(rng.normal(3.0, 1.0, 20))
        cover += lo <= 3.0 <= hi
        assert 0.4 < hi - lo < 1.5  # about 2 x 1.96 / sqrt(20) = 0.88
    assert cover >= 50  # 95 % nominal; 60 draws
    assert bootstrap_interval([4.0, 4.0, 4.0]) == (4.0, 4.0)
    assert all(math.isnan(x) for x in bootstrap_interval([1.0]))


@pytest.mark.parametrize("p, paper, lo, hi, expected", [
    (0.001, (20, 30), 25, 35, "reproduced"),  # ranges overlap
    (0.001, (20, 30), 31, 35, "direction only"),
    (0.001, 7.0, 4, 5, "direction only"),
    (0.001, None, 0.1, 0.2, "reproduced"),  # a direction only claim
    (0.02, (20, 30), 25, 28, "not reproduced"),  # p not below 0.01
    (None, 7.0, 6, 8, "reproduced"),  # a magnitude only claim
    (None, 7.0, 4, 5, "not reproduced"),
    (None, 7.0, math.nan, math.nan, "not reproduced"),
])
def test_verdict_rule_of_the_issue(p, paper, lo, hi, expected):
    assert verdict(p, paper, lo, hi) == expected


def test_paper_in_interval():
    assert paper_in_interval([5, 6], 6.0, 9.0) and not paper_in_interval([5, 6], 6.5, 9.0)
    assert paper_in_interval(None, 0, 1) is None


def test_habituation_and_overtake_steps_by_hand():
    r = [0.0, 0.3, 0.2, 0.01, 0.2, 0.01, 0.0, 0.0]
    assert habituation_step(r) == 5
    assert habituation_step(r, stop=4) == 3
    assert habituation_step([0.3, 0.3]) is None
    assert overtake_step([1, 1, 1, 1], [0, 0, 2, 2]) == 2
    assert overtake_step([1, 1], [2, 2]) is None  # larger from the start: no overtake


def _novel_trials(rng, effect: float, trials: int = 25, steps: int = 100) -> Trials:
    """Trials of the novel-surprise layout (red, blue, NOOP) with blue chosen over actions
    26-35 with probability 0.3 + effect and red with 0.3."""
    names = ("REACHTOUCH(red)", "REACHTOUCH(blue)", "NOOP")
    action = np.full((trials, steps), 2)
    u = rng.random((trials, 10))
    action[:, 25:35] = np.where(u < 0.3 + effect, 1, np.where(u < 0.6 + effect, 0, 2))
    reward = np.zeros((trials, steps))
    return Trials(names, action, reward, np.zeros((trials, steps, 2)), np.full((trials, 2), -1),
                  np.zeros((trials, 3), int))


def test_a_planted_novelty_effect_is_reproduced_and_a_null_one_is_not():
    rng = np.random.default_rng(3)
    novelty = claim("novel.novelty")
    planted = [_novel_trials(rng, 0.2) for _ in range(10)]
    null = [_novel_trials(rng, 0.0) for _ in range(10)]
    rows = evaluate([novelty], {"novel-surprise": planted})
    assert rows[0]["verdict"] == "reproduced" and rows[0]["seeds_holding"] >= 9
    assert rows[0]["ci_low"] < 0.2 < rows[0]["ci_high"]
    rows = evaluate([novelty], {"novel-surprise": null})
    assert rows[0]["verdict"] == "not reproduced" and rows[0]["p_value"] > 0.01
    # One seed: the trials are the units; 25 trials of a strong effect suffice.
    one = measure(novelty, [_novel_trials(rng, 0.4)])
    assert one["seeds"] == 1 and one["p_raw"] < 0.01 and one["ci_low"] > 0.0


def test_habituation_claim_measures_the_step_and_tests_the_level():
    names = ("SEARCHTRACK(green)", "REACHTOUCH(green)", "NOOP")
    rng = np.random.default_rng(4)

    def run(settle):
        reward = np.where(np.arange(100) < settle, 0.3, 0.0) + rng.normal(0, 0.001, (25, 100))
        return Trials(names, np.zeros((25, 100), int), reward, np.zeros((25, 100, 2)),
                      np.full((25, 2), -1), np.zeros((25, 3), int))

    hab = claim("table.habituation")
    rows = evaluate([hab], {"table": [run(s) for s in (22, 24, 25, 26, 27, 23, 25, 28, 24, 26)]})
    assert rows[0]["estimate"] == pytest.approx(25.0) and rows[0]["verdict"] == "reproduced"
    assert rows[0]["seeds_holding"] == 10
    late = evaluate([hab], {"table": [run(s) for s in (45, 46, 47, 48, 49, 50, 45, 46, 47, 48)]})
    assert late[0]["verdict"] == "not reproduced"  # reward over actions 31-40 is not negligible


def test_a_one_trial_run_has_an_estimate_but_no_interval_and_no_verdict_beyond_its_evidence():
    """A physics run of one trial per experiment (robot time is dear): every claim is
    measured, its interval is undefined rather than an error, and nothing is 'reproduced'
    on one trial's evidence."""
    rng = np.random.default_rng(5)
    rows = evaluate([claim("novel.novelty")], {"novel-surprise": [_novel_trials(rng, 0.4, trials=1)]})
    row = rows[0]
    assert np.isfinite(row["estimate"]) and row["seeds"] == 1
    assert np.isnan(row["ci_low"]) and np.isnan(row["ci_high"])
    assert row["verdict"] != "reproduced"
