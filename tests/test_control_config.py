"""The scenario's `control:` block: loaded by the typed-YAML loader, checked with the same error rules."""

import pytest

from dexter_drake.control_config import ControlConfig, quiescence_config, saccade_grid
from dexter_drake.errors import ConfigError
from dexter_drake.scenario import loads_scenario


def test_a_partial_block_overrides_only_what_it_names():
    sc = loads_scenario("name: x\ncontrol: {head: {period: 0.1, track: {gain: 0.2}}, arm: {approach: {rise: 0.1}}}")
    default = ControlConfig()
    assert sc.control.head.period == 0.1 and sc.control.head.track.gain == 0.2
    assert sc.control.head.track.damping == default.head.track.damping  # the rest of track kept
    assert sc.control.arm.approach.rise == 0.1 and sc.control.arm.approach.slope == default.arm.approach.slope
    assert sc.control.arm == ControlConfig(arm=sc.control.arm).arm
    assert loads_scenario("name: y").control == default


@pytest.mark.parametrize("block,field", [
    ("{head: {period: 0.0}}", "control.head.period"),
    ("{head: {offset: 0.05}}", "control.head.offset"),  # not below the 0.04 s period
    ("{arm: {reach: {gain: 2.5}}}", "control.arm.reach.gain"),
    ("{arm: {touch: {max_step: -0.1}}}", "control.arm.touch.max_step"),
    ("{head: {saccade_grid: {pan_range: [0.5, -0.5]}}}", "control.head.saccade_grid.pan_range"),
    ("{arm: {contact_threshold: 3.0}}", "control.arm.contact_threshold"),  # above the 2 N reference
    ("{head: {track_predicate: {epsilon: 0.0}}}", "control.head.track_predicate.epsilon"),
    ("{head: {perod: 0.1}}", "control.head.perod"),  # misspelt: unknown field
    ("{arm: {period: .nan}}", "control.arm.period"),  # non-finite
    ("{head: {track: {gain: fast}}}", "control.head.track.gain"),
])
def test_a_bad_field_is_one_error_naming_file_and_field(block, field):
    with pytest.raises(ConfigError) as e:
        loads_scenario(f"name: bad\ncontrol: {block}\n", "bad.yaml")
    assert str(e.value).startswith(f"bad.yaml: {field}:"), str(e.value)


def test_converters_give_the_library_types():
    c = ControlConfig()
    q = quiescence_config(c.head.track_predicate)
    assert (q.epsilon, q.filter_time_constant, q.hold, q.release) == (30.0, 0.15, 0.3, 0.2)
    g = saccade_grid(c.head.saccade_grid)
    assert g.cells == (5, 3) and g.pan_range == (-0.9, 0.9)
