"""The four-valued predicate and its quiescence detector (paper Eqs. 1 and 3)."""

import math

import numpy as np
import pytest

from dexter_drake.predicate import (
    Predicate, QuiescenceConfig, filtered_rate, initial_state, parse_state, predicate_of,
    quiescence_step, state_symbol)


def run(values, config, dt=1.0, **kwargs):
    state = initial_state()
    out = []
    for v in values:
        state = quiescence_step(state, v, dt, config, **kwargs)
        out.append(predicate_of(state).symbol)
    return "".join(out), state


def test_symbols_round_trip():
    assert state_symbol([Predicate.UNKNOWN, Predicate.UNDEFINED, 0, 1]) == "X-01"
    assert parse_state("X-01") == (Predicate.UNKNOWN, Predicate.UNDEFINED,
                                   Predicate.TRANSIENT, Predicate.QUIESCENT)
    assert Predicate.from_value(float("nan")) == Predicate.UNKNOWN
    with pytest.raises(ValueError):
        Predicate.from_symbol("2")


def test_unfiltered_detector_follows_the_threshold():
    dut = QuiescenceConfig(epsilon=0.1)
    # Differences: -, 1.0, 0.5, 0.05, 0.0, 0.3
    symbols, _ = run([0.0, 1.0, 1.5, 1.55, 1.55, 1.85], dut)
    assert symbols == "000110"


def test_not_running_is_unknown_and_no_stimulus_is_undefined():
    dut = QuiescenceConfig(epsilon=0.1)
    assert run([1.0, 1.0], dut, running=False)[0] == "XX"
    assert run([1.0, 1.0], dut, defined=False)[0] == "--"
    # NaN is undefined and never enters the filter.
    symbols, state = run([1.0, float("nan")], dut)
    assert symbols == "0-"
    assert not np.isnan(state).any()


def test_hold_prevents_chatter():
    dut = QuiescenceConfig(epsilon=0.1, hold=3.0)
    # Quiet from the second difference on; needs 3 quiet samples before 1.
    symbols, _ = run([0.0, 1.0, 1.0, 1.0, 1.0, 1.0], dut)
    assert symbols == "000011"


def test_release_keeps_quiescence_through_a_blip():
    dut = QuiescenceConfig(epsilon=0.1, release=2.0)
    symbols, _ = run([0.0, 0.0, 0.5, 0.5, 1.0, 1.5], dut)
    # Differences -, 0, .5, 0, .5, .5: quiescent at the 2nd sample; an isolated loud
    # sample is tolerated, two in a row (a stretch of `release`) are not.
    assert symbols == "011110"


def test_low_pass_filter_converges_to_a_constant_rate():
    dut = QuiescenceConfig(epsilon=1e-3, filter_time_constant=0.05)
    state = initial_state()
    for k in range(2000):
        state = quiescence_step(state, 0.2 * k * 0.001, 0.001, dut)
    assert math.isclose(filtered_rate(state), 0.2, rel_tol=1e-9)
    assert predicate_of(state) == Predicate.TRANSIENT


def test_given_rate_is_used_instead_of_the_difference():
    dut = QuiescenceConfig(epsilon=0.1)
    state = quiescence_step(initial_state(), 5.0, 1.0, dut, rate=0.05)
    assert predicate_of(state) == Predicate.QUIESCENT
    state = quiescence_step(state, 5.0, 1.0, dut, rate=-0.5)
    assert predicate_of(state) == Predicate.TRANSIENT


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="epsilon"):
        QuiescenceConfig(epsilon=-1.0)
