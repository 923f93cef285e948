"""The scenario director: relocation law, placements on the table, objects at rest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexter_drake import director as D
from dexter_drake.sampled_world import object_position, relocation_variance_m2
from dexter_drake.scenario import resolve_scenario

THREE = resolve_scenario("three-objects")
NOVEL = resolve_scenario("novel-surprise")


def _placements(scenario, name, draws, step=0):
    """Positions of ball `name` over `draws` independent (trial, step) keys."""
    out = []
    for trial in range(draws):
        dut = D.scene_at(scenario, step, seed=7, trial=trial)
        out.append(next(p for p in dut if p.name == name).position)
    return np.array(out)


def _variance_and_se(x: np.ndarray) -> tuple[float, float]:
    """Unbiased sample variance and its standard error from the 4th central moment."""
    n = len(x)
    d = x - x.mean()
    var = float(d @ d / (n - 1))
    m4 = float(np.mean(d ** 4))
    se = math.sqrt(max(m4 - var * var * (n - 3) / (n - 1), 0.0) / n)
    return var, se


@pytest.mark.parametrize("name", ["red_ball", "yellow_ball", "blue_ball"])
def test_relocations_follow_the_scenarios_variance(name):
    """Over many relocations the per-axis variance is the scenario's, truncated to the
    usable table top, within 4 standard errors (a seeded test: deterministic)."""
    pos = _placements(THREE, name, 3000)
    expected = D.expected_relocation_variance(THREE, name)
    for axis in range(2):
        var, se = _variance_and_se(pos[:, axis])
        assert abs(var - expected[axis]) < 4.0 * se, (name, axis, var, expected[axis], se)


def test_the_variances_are_told_apart():
    """The test above can fail: red's placements are not yellow's or blue's law."""
    red = _placements(THREE, "red_ball", 3000)
    var, se = _variance_and_se(red[:, 1])
    for other in ("yellow_ball", "blue_ball"):
        assert abs(var - D.expected_relocation_variance(THREE, other)[1]) > 10.0 * se


def test_only_the_widest_spread_is_cut_by_the_table():
    """Red (std 1 cm) and yellow (5 cm) fit the table: their variance is the scenario's.
    Blue (std 25 cm, the table's near edge 19 cm away) is bounded by the table."""
    ratio = {n: np.divide(D.expected_relocation_variance(THREE, n),
                          relocation_variance_m2(next(o for o in THREE.objects if o.name == n)))
             for n in ("red_ball", "yellow_ball", "blue_ball")}
    np.testing.assert_allclose(ratio["red_ball"], 1.0, rtol=1e-4)
    np.testing.assert_allclose(ratio["yellow_ball"], 1.0, rtol=1e-4)
    assert np.all(ratio["blue_ball"] < 0.7)
    # What the paper's hypothesis needs survives: realised variances red < yellow < blue.
    realised = [np.sum(D.expected_relocation_variance(THREE, n)) for n in ("red_ball", "yellow_ball", "blue_ball")]
    assert realised[0] < realised[1] < realised[2]


def test_truncated_normal_variance_analytic_cases():
    assert D.truncated_normal_variance(2.0, -math.inf, math.inf) == pytest.approx(4.0)
    # A half-normal: variance sigma^2 (1 - 2/pi).
    assert D.truncated_normal_variance(1.0, 0.0, math.inf) == pytest.approx(1.0 - 2.0 / math.pi)
    # A narrow symmetric window tends to a uniform: width^2 / 12.
    assert D.truncated_normal_variance(1.0, -0.01, 0.01) == pytest.approx(0.02 ** 2 / 12.0, rel=1e-3)


def test_first_draw_is_the_sampled_worlds_relocation_law():
    """Both worlds share one law: where the first draw fits, it is object_position's."""
    shared = 0
    for trial in range(50):
        dut = {p.name: p for p in D.scene_at(THREE, 3, seed=1, trial=trial)}
        for index, obj in enumerate(THREE.objects):
            if obj.shape != "ball" or dut[obj.name].attempts != 1:
                continue
            law = object_position(obj, index, 3, 1, trial)
            np.testing.assert_allclose(dut[obj.name].position[:2], law[:2])
            shared += 1
    assert shared > 50


def test_balls_rest_on_the_table_without_overlap():
    top = D.table_top(THREE)
    for trial in range(200):
        dut = D.scene_at(THREE, 0, seed=3, trial=trial)
        for p in dut:
            assert p.present and not p.clamped
            assert p.position[2] == pytest.approx(top.height + 0.04)
            assert top.contains(p.position, 0.04)
        for i in range(len(dut)):
            for j in range(i):
                gap = np.linalg.norm(np.subtract(dut[i].position[:2], dut[j].position[:2]))
                assert gap >= 0.08


def test_appearance_and_displacement():
    """novel-surprise: blue absent before 25 actions; red's nominal moves 25 cm at 50."""
    before = {p.name: p for p in D.scene_at(NOVEL, 24, 0, 0)}
    after = {p.name: p for p in D.scene_at(NOVEL, 25, 0, 0)}
    assert not before["blue_ball"].present and after["blue_ball"].present
    red = [np.array([next(p for p in D.scene_at(NOVEL, s, 0, t) if p.name == "red_ball").position
                     for t in range(400)]).mean(axis=0) for s in (49, 50)]
    assert red[0][1] == pytest.approx(0.22, abs=0.02)
    assert red[1][1] == pytest.approx(-0.03, abs=0.02)


def test_reproducible_and_keyed():
    a = D.scene_at(THREE, 5, seed=2, trial=1)
    assert a == D.scene_at(THREE, 5, seed=2, trial=1)
    assert a != D.scene_at(THREE, 6, seed=2, trial=1)
    assert a != D.scene_at(THREE, 5, seed=2, trial=2)
