"""Scenario files: the shipped ones load; bad ones name the file and the field."""

import pytest

from dexter_drake.errors import ConfigError
from dexter_drake.scenario import SHIPPED, loads_scenario, parse_behaviour, resolve_scenario


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_scenarios_load(name):
    dut = resolve_scenario(name)
    assert dut.objects, name
    assert any(o.shape == "table" for o in dut.objects)


def test_paper_values_in_shipped_scenarios():
    three = {o.colour: o for o in resolve_scenario("three-objects").objects}
    assert [three[c].relocation_variance for c in ("red", "yellow", "blue")] == [0.01, 0.05, 0.25]
    novel = {o.colour: o for o in resolve_scenario("novel-surprise").objects}
    assert novel["blue"].appears_after == 25
    (move,) = novel["red"].displacements
    assert move.after == 50 and sum(x * x for x in move.offset) ** 0.5 == pytest.approx(0.25)


@pytest.mark.parametrize("text, field, reason", [
    ("objects: [{name: a, colour: mauve}]", "objects[0].colour", "unknown colour"),
    ("objects: [{name: a, colour: red, position: [1, .nan, 0]}]", "objects[0].position[1]", "finite"),
    ("objects: [{name: a, colour: red, positon: [1, 0, 0]}]", "objects[0].positon", "unknown field"),
    ("objects: [{name: a, colour: red, relocation_variance: -0.1}]",
     "objects[0].relocation_variance", ">= 0"),
    ("objects: [{name: a, colour: red}]\nbehaviours: ['REACHTOUCH(blue)']", "behaviours[0]",
     "no object of colour"),
    ("objects: [{name: a, colour: red, appears_after: 2.5}]", "objects[0].appears_after", "integer"),
    ("name: [", "", "broken YAML"),
    ("cameras: {settle_frames: 0}", "cameras.settle_frames", ">= 1"),
    ("cameras: {settle_gap_frames: -1}", "cameras.settle_gap_frames", ">= 0"),
    ("cameras: {settle_frames: 1.5}", "cameras.settle_frames", "integer"),
])
def test_bad_scenarios_name_the_field(text, field, reason):
    with pytest.raises(ConfigError) as info:
        loads_scenario(text, name="bad.yaml")
    assert info.value.file == "bad.yaml"
    assert info.value.field == field
    assert reason in info.value.reason
    assert str(info.value).startswith("bad.yaml")


def test_behaviour_parsing():
    assert parse_behaviour("REACHTOUCH(red)") == ("REACHTOUCH", "red")
    with pytest.raises(ValueError):
        parse_behaviour("GRASP(red)")
