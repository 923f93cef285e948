"""The physics benches' configuration chain (`bench/physics_configs.py`) stays applicable."""

import pytest

from bench import physics_configs
from dexter_drake.scenario import resolve_scenario, validate


@pytest.mark.parametrize("experiment", ["table", "three-objects", "novel-surprise"])
def test_every_configuration_applies_to_every_experiment_and_is_a_valid_scenario(experiment):
    today = resolve_scenario(experiment)
    built = [physics_configs.apply(today, overrides) for _, overrides in physics_configs.CONFIGS]
    for scenario in built:
        validate(scenario)
    assert built[-1] == today  # the chain ends at today's defaults
    for older, newer in zip(built, built[1:]):
        assert older != newer  # each link is one speed-up, so it changes something


def test_each_override_sets_the_named_field_and_an_unknown_one_is_named():
    today = resolve_scenario("three-objects")
    old = physics_configs.apply(today, {"cameras.render_on_demand": False, "control.arm.reach.gain": 0.3})
    assert old.cameras.render_on_demand is False and old.control.arm.reach.gain == 0.3
    assert today.cameras.render_on_demand is True  # the original is not changed
    with pytest.raises(KeyError, match="no field 'rendr' in Cameras"):
        physics_configs.apply(today, {"cameras.rendr": False})
