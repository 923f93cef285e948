"""The sampled world: relocation statistics, appearances and displacements, likelihoods,
reproducible draws, the calibration file and its refit from robot outcomes."""

import dataclasses

import numpy as np
import pytest

from dexter_drake.errors import ConfigError
from dexter_drake.sampled_world import (FEATURE_DIMS, OutcomeRecord, SampledWorld, fit_calibration,
                                        ball_radius, load_calibration, paper_calibration,
                                        relocation_variance_m2, table_top)
from dexter_drake.scenario import resolve_scenario


def _world(name="three-objects"):
    scenario = resolve_scenario(name)
    return SampledWorld(scenario, paper_calibration(), scenario.behaviours), scenario


def test_relocation_has_the_scenario_variance_truncated_to_the_table():
    from dexter_drake.director import expected_relocation_variance

    dut, scenario = _world()
    top = table_top(scenario)
    for action, obj in enumerate(scenario.objects[1:]):
        xy = np.array([dut.features(action, k, seed=1, trial=0)[:2] for k in range(3000)])
        noise = paper_calibration().reachtouch.noise[0] ** 2
        variance = relocation_variance_m2(obj)
        assert variance == pytest.approx(obj.relocation_variance ** 2)  # the paper's spreads, in m
        expected = np.array(expected_relocation_variance(scenario, obj.name))
        np.testing.assert_allclose(xy.var(axis=0), expected + noise, rtol=0.1)
        assert all(top.contains(dut._position(action + 1, k, 1, 0), ball_radius(obj)) for k in range(3000))
    # The widest spread is the one the table bounds (the test above can fail without the law).
    assert expected[0] < 0.6 * relocation_variance_m2(obj)


def test_appearance_and_displacement():
    dut, scenario = _world("novel-surprise")
    red, blue = 0, 1
    assert dut.defined(24) == (True, False) and dut.defined(25) == (True, True)
    assert np.all(np.isnan(dut.features(blue, 24, 0, 0)))
    assert dut.outcome(24, blue, 0, 0).success is False
    before = np.mean([dut.features(red, k, 0, 0)[:2] for k in range(0, 50)], axis=0)
    after = np.mean([dut.features(red, k, 0, 0)[:2] for k in range(50, 100)], axis=0)
    assert np.linalg.norm(after - before) == pytest.approx(0.25, abs=0.06)


def test_features_have_the_paper_dimensions_and_units():
    dut, _ = _world("table")
    st, rt = dut.features(0, 0, 0, 0), dut.features(1, 0, 0, 0)
    assert st.shape == (FEATURE_DIMS["SEARCHTRACK"],) and rt.shape == (FEATURE_DIMS["REACHTOUCH"],)
    assert 0 < st[0] < 320 and 0 < st[1] < 240 and st[4] > 100  # pixels; area in px^2
    assert rt[6] == pytest.approx(0.7 * 1.1 * 0.04, rel=0.3)  # the table top's volume, m^3


def test_draws_are_reproducible_and_independent_of_order():
    dut, _ = _world()
    a = dut.outcome(7, 2, seed=5, trial=3)
    dut.outcome(3, 1, seed=5, trial=3)
    b = dut.outcome(7, 2, seed=5, trial=3)
    assert a.features == b.features and a.success == b.success
    np.testing.assert_array_equal(a.context, b.context)
    assert dut.outcome(7, 2, seed=6, trial=3).features != a.features
    noop = dut.outcome(7, 3, seed=5, trial=3)
    assert noop.features == () and noop.success is False


def test_success_follows_the_likelihood():
    dut, _ = _world("table")
    rates = [np.mean([dut.outcome(k, a, 2, 0).success for k in range(2000)]) for a in (0, 1)]
    assert rates[0] == pytest.approx(0.95, abs=0.02) and rates[1] == pytest.approx(0.9, abs=0.02)


def test_shipped_calibration_loads_and_bad_ones_name_the_field(tmp_path):
    assert paper_calibration().name == "paper"
    bad = tmp_path / "cal.yaml"
    bad.write_text("reachtouch: {success_in_range: 1.5, success_out_of_range: 0.1,"
                   " noise: [0,0,0,0,0,0,0], model_scale: [1,1,1,1,1,1,1]}\n")
    with pytest.raises(ConfigError, match=r"reachtouch\.success_in_range"):
        load_calibration(bad)
    bad.write_text("searchtrack: {noise: [1, 2]}\n")
    with pytest.raises(ConfigError, match=r"searchtrack\.noise"):
        load_calibration(bad)


def test_fit_calibration_recovers_synthetic_robot_outcomes():
    rng = np.random.default_rng(8)
    records = []
    for _ in range(400):
        near = rng.random() < 0.5
        x = np.array([0.5, 0.2, 0.8]) if near else np.array([1.8, 0.0, 0.8])
        f = np.concatenate([x, rng.normal(0, 0.02, 3), [2.7e-4 * (1 + rng.normal(0, 0.1))]])
        success = rng.random() < (0.7 if near else 0.2)
        records.append(OutcomeRecord("REACHTOUCH(red)", success, tuple(f)))
    records.append(("SEARCHTRACK(red)", True, (1, 2, 0, 0, 5)))
    dut = fit_calibration(records)
    assert dut.reachtouch.success_in_range == pytest.approx(0.7, abs=0.07)
    assert dut.reachtouch.success_out_of_range == pytest.approx(0.2, abs=0.06)
    np.testing.assert_allclose(dut.reachtouch.noise[3:6], 0.02, rtol=0.15)
    assert dut.reachtouch.noise[6] == pytest.approx(0.1, rel=0.15)
    # Too few SEARCHTRACK records: its rates stay the base calibration's.
    assert dut.searchtrack == dataclasses.replace(paper_calibration().searchtrack)
    with pytest.raises(ValueError, match="features"):
        fit_calibration([("REACHTOUCH(red)", True, (1.0, 2.0))])


def test_the_unpolled_world_answers_the_request_on_its_input_and_follows_its_changes():
    """`SampledWorldSystem(polled=False)`: its output is `SampledWorld.outcome` of the request
    and parameters now (Drake's cache follows both), and a request naming no action is an error."""
    from dexter_drake.systems.sampled_world import SampledWorldSystem

    scenario = resolve_scenario("three-objects")
    world = SampledWorld(scenario, paper_calibration(), scenario.behaviours)
    dut = SampledWorldSystem(world, 3, 1, polled=False)
    context = dut.CreateDefaultContext()
    port = dut.get_input_port()

    def same(outcome, want):
        assert (outcome.request_id, outcome.action, outcome.success, outcome.features, outcome.defined) == \
            (want.request_id, want.action, want.success, want.features, want.defined)
        np.testing.assert_array_equal(outcome.context, want.context)

    for step, action in ((0, 2), (1, 0), (1, 1), (7, 3)):
        port.FixValue(context, [float(step), float(action)])
        same(dut.get_output_port().Eval(context), world.outcome(step, action, 3, 1))
    dut.set_trial(context, 4, 2)  # new keys, the same request: a new answer
    same(dut.get_output_port().Eval(context), world.outcome(7, 3, 4, 2))
    port.FixValue(context, [8.0, -1.0])
    with pytest.raises(ValueError, match="names no action"):
        dut.get_output_port().Eval(context)
