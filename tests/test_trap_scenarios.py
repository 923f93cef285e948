"""The scenarios that test a curiosity: they load, their new fields are checked, and the
sampled world and the scenario director follow their laws (noisy TV, unreachable, drifting,
many objects)."""

import math

import numpy as np
import pytest

from dexter_drake import director as D
from dexter_drake.app.run_config import explorer_config
from dexter_drake.errors import ConfigError
from dexter_drake.sampled_world import SampledWorld, object_position, paper_calibration
from dexter_drake.scenario import TRAPS, loads_scenario, resolve_scenario

CAL = paper_calibration()


@pytest.mark.parametrize("name", sorted(TRAPS))
def test_trap_scenarios_load_and_name_their_trap(name):
    dut = resolve_scenario(name)
    balls = [o for o in dut.objects if o.shape == "ball"]
    assert len(dut.behaviours) == len(balls)
    if TRAPS[name] is not None:
        assert TRAPS[name] in [o.name for o in balls]
    world = SampledWorld(dut, CAL, dut.behaviours)  # every behaviour has its object
    assert len(world.behaviours) == len(balls)


def test_many_objects_has_at_least_six_distinct_colours():
    dut = resolve_scenario("many-objects")
    colours = [o.colour for o in dut.objects if o.shape == "ball"]
    assert len(colours) >= 6 and len(set(colours)) == len(colours)


@pytest.mark.parametrize("text, field, reason", [
    ("objects: [{name: a, colour: red, relocation_law: poisson}]", "objects[0].relocation_law", "one of"),
    ("objects: [{name: a, colour: red, relocation_law: uniform}]", "objects[0].relocation_extent", "half-widths"),
    ("objects: [{name: a, colour: red, relocation_law: uniform, relocation_extent: [0.1, -1]}]",
     "objects[0].relocation_extent", "> 0"),
    ("objects: [{name: a, colour: red, relocation_extent: [0.1, 0.1]}]", "objects[0].relocation_extent",
     "only the 'uniform'"),
    ("objects: [{name: a, colour: red, drift: [0, 0.01]}]", "objects[0].drift", "3 finite"),
    ("objects: [{name: t, colour: green, shape: table, drift: [0, 0.01, 0]}]", "objects[0].drift",
     "only a ball"),
])
def test_bad_trap_fields_name_the_field(text, field, reason):
    with pytest.raises(ConfigError) as info:
        loads_scenario(text, name="bad.yaml")
    assert info.value.field == field and reason in info.value.reason


def _tv():
    scenario = resolve_scenario("noisy-tv")
    index = next(i for i, o in enumerate(scenario.objects) if o.name == "tv_ball")
    return scenario, index, scenario.objects[index]


def test_the_noisy_tv_is_redrawn_uniformly_over_its_extent_at_every_action():
    scenario, index, tv = _tv()
    p = np.array([object_position(tv, index, step, 3, trial) for trial in range(20) for step in range(50)])
    offset = p[:, :2] - np.asarray(tv.position[:2])
    extent = np.asarray(tv.relocation_extent)
    assert np.all(np.abs(offset) <= extent)
    # Uniform on [-e, e]: variance e^2 / 3 (standard error of the variance of 1000 draws ~ 3.6 %).
    np.testing.assert_allclose(offset.var(axis=0), extent ** 2 / 3.0, rtol=0.12)
    # Successive actions are independent: the lag-1 correlation is small.
    x = offset[:, 0].reshape(20, 50)
    lag = np.mean([np.corrcoef(r[:-1], r[1:])[0, 1] for r in x])
    assert abs(lag) < 0.1
    # Its variance is larger than the blue ball's on the robot's table.
    assert np.sum(extent ** 2 / 3.0) > np.sum(D.expected_relocation_variance(scenario, "blue_ball"))


def test_the_director_places_the_noisy_tv_by_the_same_law_on_the_table():
    scenario, index, tv = _tv()
    top = D.table_top(scenario)
    first = 0
    for trial in range(30):
        placed = next(p for p in D.scene_at(scenario, 4, 1, trial) if p.name == "tv_ball")
        assert top.contains(placed.position, 0.04)
        if placed.attempts == 1:
            law = object_position(tv, index, 4, 1, trial)
            np.testing.assert_allclose(placed.position[:2], law[:2])
            first += 1
    assert first >= 20  # overlaps with the other balls are the exception


def test_the_drifting_ball_moves_its_mean_by_the_drift_per_action():
    scenario = resolve_scenario("drifting")
    index = next(i for i, o in enumerate(scenario.objects) if o.name == "drifting_ball")
    obj = scenario.objects[index]
    world = SampledWorld(scenario, CAL, scenario.behaviours)
    action = list(world.behaviours).index("REACHTOUCH(cyan)")
    for step in (0, 50, 99):
        y = np.mean([world.features(action, step, 0, t)[1] for t in range(200)])
        assert y == pytest.approx(obj.position[1] + step * obj.drift[1], abs=0.004)
        placed = next(p for p in D.scene_at(scenario, step, 0, 0) if p.name == "drifting_ball")
        assert placed.position[1] == pytest.approx(obj.position[1] + step * obj.drift[1], abs=0.05)


def test_the_unreachable_ball_succeeds_only_at_the_out_of_reach_rate():
    scenario = resolve_scenario("unreachable")
    world = SampledWorld(scenario, CAL, scenario.behaviours)
    far = list(world.behaviours).index("REACHTOUCH(orange)")
    assert world.success_probability(far, 0, 0, 0) == CAL.reachtouch.success_out_of_range
    red = list(world.behaviours).index("REACHTOUCH(red)")
    assert world.success_probability(red, 0, 0, 0) == CAL.reachtouch.success_in_range
    wins = [world.outcome(k, far, 0, t).success for t in range(20) for k in range(20)]
    assert math.isclose(np.mean(wins), CAL.reachtouch.success_out_of_range, abs_tol=0.05)


@pytest.mark.render
@pytest.mark.parametrize("scenario_name", ["many-objects", "noisy-tv"])
def test_every_ball_colour_segments_in_the_rendered_images(scenario_name):
    """Each ball's colour class finds it in both cameras where the pinhole projection puts it,
    and no other class claims its centre (the new colour classes in a Drake render)."""
    from pydrake.systems.analysis import Simulator
    from scipy.ndimage import binary_opening

    from dexter_drake import perception as P
    from dexter_drake.colours import COLOURS
    from dexter_drake.diagrams.station import make_station

    scenario = resolve_scenario(scenario_name)
    dut = make_station(scenario, cameras=True)
    context = dut.diagram.CreateDefaultContext()
    dut.hold(context)
    simulator = Simulator(dut.diagram, context)
    simulator.Initialize()
    simulator.AdvanceTo(0.002)
    balls = [o for o in scenario.objects if o.shape == "ball"]
    for camera_name, camera in dut.info.cameras.items():
        rgb = np.array(dut.diagram.GetOutputPort(f"{camera_name}.rgb_image").Eval(context).data)
        X_WC = dut.diagram.GetOutputPort(f"{camera_name}.pose").Eval(context)
        hsv = P.rgb_to_hsv(rgb[:, :, :3])
        for ball in balls:
            mask = binary_opening(P.segment_hsv(hsv, COLOURS[ball.colour]), structure=np.ones((3, 3)))
            assert mask.sum() > 30, f"{ball.name} not seen by {camera_name}"
            p_C = X_WC.inverse().multiply(np.asarray(ball.position, float))
            u, v = (camera.K @ p_C)[:2] / p_C[2]
            rows, cols = np.nonzero(mask)
            assert abs(cols.mean() - u) < 3.0 and abs(rows.mean() - v) < 3.0, (ball.name, camera_name)
            for other in COLOURS.values():
                if other.name != ball.colour:
                    assert not P.segment_hsv(hsv, other)[int(round(v)), int(round(u))], (ball.name, other.name)


def test_a_scenario_sets_the_reward_family_and_its_options():
    text = ("objects: [{name: a, colour: red}]\nbehaviours: ['REACHTOUCH(red)']\n"
            "exploration: {reward: count, reward_options: {beta: 2.0}}")
    config, _ = explorer_config(loads_scenario(text, "s.yaml"), "s.yaml")
    assert config.make_reward().beta == 2.0
    bad = text.replace("beta: 2.0", "beta: -1.0")
    with pytest.raises(ConfigError) as info:
        explorer_config(loads_scenario(bad, "s.yaml"), "s.yaml")
    assert info.value.field == "exploration.reward_options" and "beta" in info.value.reason


def test_a_scenario_chooses_the_factored_program():
    text = "objects: [{name: a, colour: red}]\nbehaviours: ['REACHTOUCH(red)']\nexploration: {q_form: factored}"
    config, _ = explorer_config(loads_scenario(text, "s.yaml"), "s.yaml")
    assert config.q_form == "factored"
    with pytest.raises(ConfigError) as info:
        explorer_config(loads_scenario(text.replace("factored", "deep"), "s.yaml"), "s.yaml")
    assert info.value.field == "exploration.q_form"


@pytest.mark.physics
def test_the_noisy_tv_on_the_robot_with_a_family_that_reads_models():
    """The trap scene runs on the simulated robot (director, perception of the new colour) and
    a model-reading family gets its models through the physics diagram's ports."""
    import dataclasses

    from dexter_drake.diagrams.exploration import build_exploration, run_physics_trial

    scenario = resolve_scenario("noisy-tv")
    config, model_config = explorer_config(scenario)
    config = dataclasses.replace(config, reward="entropy_change")
    built = build_exploration(scenario, CAL, config, model_config, 0, 0)
    assert all(built.explorer.model_port(i) is not None for i in range(len(config.actions)))
    dut = run_physics_trial(scenario, CAL, config, model_config, seed=0, trial=0, actions=3)
    r = dut.result
    assert r.action.shape == (3,) and np.all(np.isfinite(r.reward))
    assert [o.request_id for o in dut.outcomes] == [0, 1, 2]
    assert all(len(o.defined) == 4 for o in dut.outcomes)
