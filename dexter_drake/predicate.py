"""The four-valued predicate of the paper, shared by both layers.

Eq. (1) summarises a controller by p(phi, phi-dot) and Eq. (3) summarises an
affordance model by p(Sigma-dot); both take values in {X, -, 0, 1}. One type and
one quiescence detector serve both, so the symmetry the paper points out between
control programs and knowledge structures is visible in the code.

Values are small integers so that a predicate travels on a numeric Drake port:
X = -2 (unknown: not running / no experience), "-" = -1 (undefined reference:
no target stimulus / undefined features), 0 = transient, 1 = quiescent.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Sequence

import numpy as np


class Predicate(enum.IntEnum):
    """p in {X, -, 0, 1} (paper Eqs. 1 and 3)."""

    UNKNOWN = -2  # "X": not running, or no experience yet
    UNDEFINED = -1  # "-": no target stimulus / undefined features
    TRANSIENT = 0  # "0": |rate| > epsilon
    QUIESCENT = 1  # "1": |rate| <= epsilon

    @property
    def symbol(self) -> str:
        """The paper's symbol: "X", "-", "0" or "1"."""
        return _SYMBOLS[self]

    @classmethod
    def from_symbol(cls, symbol: str) -> "Predicate":
        """Inverse of `symbol`; raises ValueError on anything else."""
        for p, s in _SYMBOLS.items():
            if s == symbol:
                return p
        raise ValueError(f"not a predicate symbol: {symbol!r} (use X, -, 0 or 1)")

    @classmethod
    def from_value(cls, value: float) -> "Predicate":
        """Decodes a value read from a numeric port; NaN or junk reads as X."""
        if value is None or not math.isfinite(value):
            return cls.UNKNOWN
        try:
            return cls(int(round(value)))
        except ValueError:
            return cls.UNKNOWN


#: The members as module constants: hot loops read these (an enum member looked up on its
#: class goes through `EnumType.__getattr__`, a slow path in Python 3.11).
UNKNOWN, UNDEFINED, TRANSIENT, QUIESCENT = (Predicate.UNKNOWN, Predicate.UNDEFINED, Predicate.TRANSIENT,
                                            Predicate.QUIESCENT)

_SYMBOLS = {
    Predicate.UNKNOWN: "X",
    Predicate.UNDEFINED: "-",
    Predicate.TRANSIENT: "0",
    Predicate.QUIESCENT: "1",
}


#: value -> predicate for the four exact values (the common case; anything else decodes slowly).
_BY_VALUE = {float(p): p for p in Predicate}
_SYMBOL_BY_VALUE = {v: _SYMBOLS[p] for v, p in _BY_VALUE.items()}
_BY_SYMBOL = {s: p for p, s in _SYMBOLS.items()}


def state_symbol(predicates: Sequence[Predicate | int | float]) -> str:
    """A predicate vector as the paper writes states, e.g. (0, -) -> "0-"."""
    # A Predicate, int or float hashes as its value, so the table needs no conversion.
    return "".join([_SYMBOL_BY_VALUE.get(p) or Predicate.from_value(float(p)).symbol
                    for p in predicates])


def parse_state(symbols: str) -> tuple[Predicate, ...]:
    """Inverse of `state_symbol`: "0-" -> (TRANSIENT, UNDEFINED)."""
    try:
        return tuple(_BY_SYMBOL[s] for s in symbols)
    except KeyError:
        return tuple(Predicate.from_symbol(s) for s in symbols)  # names the bad symbol


@dataclasses.dataclass(frozen=True)
class QuiescenceConfig:
    """Parameters of a quiescence detector.

    Attributes:
        epsilon: threshold on |rate| (units of the signal per unit of time
            between samples; epsilon_phi for controllers, epsilon_m for models).
        filter_time_constant: time constant of the first-order low-pass filter
            on the rate (same time unit as `dt`); 0 disables filtering.
        hold: how long |filtered rate| must stay <= epsilon before the predicate
            becomes 1 (hysteresis against chatter); 0 gives 1 at once.
        release: how long |filtered rate| must stay > epsilon before a
            quiescent predicate falls back to 0; 0 falls back at once.
    """

    epsilon: float
    filter_time_constant: float = 0.0
    hold: float = 0.0
    release: float = 0.0

    def __post_init__(self):
        for name in ("epsilon", "filter_time_constant", "hold", "release"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"QuiescenceConfig.{name} must be finite and >= 0, got {value}")


# Layout of a detector's state vector; a plain float vector, so it can live in
# Drake discrete state and be copied, compared and reset like any other state.
_PREV, _RATE, _HAS_PREV, _TIMER, _P = range(5)
STATE_SIZE = 5


def initial_state() -> np.ndarray:
    """Detector state before any sample: no previous value, predicate X."""
    state = np.zeros(STATE_SIZE)
    state[_P] = Predicate.UNKNOWN
    return state


def filtered_rate(state: np.ndarray) -> float:
    """The detector's current filtered rate estimate (NaN before two samples)."""
    return float(state[_RATE]) if state[_HAS_PREV] >= 2 else float("nan")


def predicate_of(state: np.ndarray) -> Predicate:
    """The predicate held in a detector state."""
    value = float(state[_P])
    p = _BY_VALUE.get(value)
    return Predicate.from_value(value) if p is None else p


def quiescence_step(state: np.ndarray, value: float, dt: float, config: QuiescenceConfig,
                    *, running: bool = True, defined: bool = True,
                    rate: float | None = None) -> np.ndarray:
    """Advances a quiescence detector by one sample and returns its new state.

    Args:
        state: the detector state (see `initial_state`); not modified.
        value: the monitored scalar (phi for a controller, Sigma for a model).
        dt: time since the previous sample (> 0); 1 for "per execution".
        config: thresholds, filter and hysteresis.
        running: False gives X (the controller is not running) and forgets the
            previous sample, so a restart is a fresh transient.
        defined: False gives "-" (no stimulus / undefined features); the
            previous sample is forgotten for the same reason.
        rate: when given, used instead of the finite difference of `value`
            (e.g. an analytic phi-dot, or a normalised change in variance).

    A NaN `value` or `rate` is treated as undefined ("-"): NaN never enters the
    filter.
    """
    # Python floats throughout (the same IEEE operations as on the array, fewer calls).
    if not running:
        return initial_state()
    value = float(value)
    if rate is not None:
        rate = float(rate)
    if not defined or not math.isfinite(value) or (rate is not None and not math.isfinite(rate)):
        new = initial_state()
        new[_P] = UNDEFINED
        return new
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt must be finite and > 0, got {dt}")
    prev, filtered, has_prev, timer, p = np.asarray(state, dtype=float).tolist()
    if rate is None:
        if has_prev < 1:
            # First sample of a run: no rate yet, the controller is transient.
            return np.array([value, filtered, 1.0, 0.0, float(TRANSIENT)])
        rate = (value - prev) / dt
    if has_prev < 2:
        filtered = rate  # the first rate initialises the filter
    else:
        tau = config.filter_time_constant
        a = 1.0 if tau == 0.0 else dt / (tau + dt)
        filtered += a * (rate - filtered)
    quiet = abs(filtered) <= config.epsilon
    current = _BY_VALUE.get(p)
    if current is None:
        current = Predicate.from_value(p)
    if current == QUIESCENT:
        # Stay at 1 until the rate has been above epsilon for `release`.
        timer = 0.0 if quiet else timer + dt
        if not quiet and timer >= config.release:
            p, timer = float(TRANSIENT), 0.0
    else:
        timer = timer + dt if quiet else 0.0
        if quiet and timer >= config.hold:
            p, timer = float(QUIESCENT), 0.0
        else:
            p = float(TRANSIENT)
    return np.array([value, filtered, 2.0, timer, p])
