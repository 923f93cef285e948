"""Tabular Q-learning over predicate states, shared by schemas and model exploration programs.

Both the schemas (learned with the MMI reward, Sec. II-4) and the model
exploration programs (learned with r_aff, Sec. III-A) are MDPs over predicate
states, learned with one-step Q-learning [Sutton & Barto 1998, Sec. 6.5]:

    Q(s, a) <- Q(s, a) + alpha * (r + gamma * max_a' Q(s', a') - Q(s, a)).

States are keys such as "0-1" (see `dexter_drake.predicate.state_symbol`).
Randomness comes from `rng_stream(seed, *keys)`, a generator derived from the
seed and the decision's coordinates (trial, step), so no generator state has to
be carried and a trial gives the same result serial or in a worker process.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Sequence

import numpy as np


def rng_stream(seed: int, *keys: int) -> np.random.Generator:
    """A generator determined by `seed` and integer `keys` (e.g. trial, step, purpose).

    Exactly `np.random.default_rng(np.random.SeedSequence([seed, *keys]))`, bit for
    bit, but faster: the SeedSequence hash of a run of 64 consecutive values of the
    second key (the step) is computed at once in numpy (`seed_words`) and cached,
    and the PCG64 is seeded from those words. Keys outside [0, 2^32) go the slow way.
    """
    entropy = (int(seed), *map(int, keys))
    if len(entropy) < 3 or not all(0 <= k <= _M32 for k in entropy):
        return np.random.default_rng(np.random.SeedSequence(list(entropy)))
    step = entropy[2]
    block = _seed_block(entropy[:2], step - step % _BLOCK, entropy[3:])
    return np.random.Generator(np.random.PCG64(_Words(block[step % _BLOCK])))


_M32 = 0xFFFFFFFF
_BLOCK = 64
# numpy's SeedSequence constants (numpy/random/bit_generator.pyx, after M. O'Neill's seed_seq_fe).
_INIT_A, _MULT_A, _INIT_B, _MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R, _POOL = 0xCA01F9DD, 0x4973F715, 4


class _Words(np.random.bit_generator.ISeedSequence):
    """A seed sequence whose state words are already computed."""

    __slots__ = ("words",)

    def __init__(self, words: np.ndarray):
        self.words = words

    def generate_state(self, n_words, dtype=np.uint32):
        if n_words != 4 or dtype != np.uint64:  # only what PCG64 asks for
            raise ValueError("precomputed words serve PCG64 only")
        return self.words.copy()


def seed_words(entropy: np.ndarray) -> np.ndarray:
    """SeedSequence(row).generate_state(4, uint64) for each row of 32-bit words, (m, 4).

    numpy's algorithm (hashmix into a pool of 4 words, mix every pair, mix in
    the remaining entropy, then draw the state) vectorised over rows.
    """
    ent = np.asarray(entropy, dtype=np.uint64)
    m, length = ent.shape
    h = _INIT_A

    def hashmix(v):
        nonlocal h
        v = v ^ np.uint64(h)
        h = (h * _MULT_A) & _M32
        v = (v * np.uint64(h)) & np.uint64(_M32)
        return v ^ (v >> np.uint64(16))

    def mix(x, y):
        r = (np.uint64(_MIX_L) * x - np.uint64(_MIX_R) * y) & np.uint64(_M32)
        return r ^ (r >> np.uint64(16))

    zero = np.zeros(m, np.uint64)
    pool = [hashmix(ent[:, i] if i < length else zero) for i in range(_POOL)]
    for src in range(_POOL):
        for dst in range(_POOL):
            if src != dst:
                pool[dst] = mix(pool[dst], hashmix(pool[src]))
    for src in range(_POOL, length):
        for dst in range(_POOL):
            pool[dst] = mix(pool[dst], hashmix(ent[:, src]))
    hb = _INIT_B
    out = np.empty((m, 2 * _POOL), np.uint32)
    for i in range(2 * _POOL):
        v = pool[i % _POOL] ^ np.uint64(hb)
        hb = (hb * _MULT_B) & _M32
        v = (v * np.uint64(hb)) & np.uint64(_M32)
        out[:, i] = v ^ (v >> np.uint64(16))
    return out.view("<u8").astype(np.uint64)


@functools.lru_cache(maxsize=1024)
def _seed_block(head: tuple[int, ...], first: int, tail: tuple[int, ...]) -> np.ndarray:
    """seed_words of (*head, first + j, *tail) for j < _BLOCK (read-only)."""
    steps = np.arange(first, first + _BLOCK, dtype=np.uint64)
    rows = np.column_stack([np.full(_BLOCK, k, np.uint64) for k in head] + [steps]
                           + [np.full(_BLOCK, k, np.uint64) for k in tail])
    words = seed_words(rows)
    words.flags.writeable = False
    return words


@dataclasses.dataclass
class QTable:
    """Q values per state key, one entry per action; unseen states read `initial`.

    Attributes:
        actions: action names, in the order of the value vectors.
        values: state key -> Q vector (len(actions)).
        initial: value of an unvisited (state, action).
    """

    actions: tuple[str, ...]
    values: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    initial: float = 0.0

    def q(self, state: str) -> np.ndarray:
        """Q vector of `state` (a copy; `initial` everywhere if unvisited)."""
        v = self.values.get(state)
        return np.full(len(self.actions), self.initial) if v is None else v.copy()

    def index(self, action: str) -> int:
        return self.actions.index(action)

    def update(self, state: str, action: int, reward: float, next_state: str | None,
               learning_rate: float, discount: float) -> float:
        """One Q-learning backup in place; `next_state=None` is terminal. Returns the TD error."""
        if not np.isfinite(reward):
            raise ValueError(f"non-finite reward {reward} for {state!r}, action {action}")
        row = self.values.setdefault(state, np.full(len(self.actions), self.initial))
        bootstrap = 0.0 if next_state is None else discount * float(np.max(self.q(next_state)))
        delta = reward + bootstrap - row[action]
        row[action] += learning_rate * delta
        return float(delta)

    def greedy(self, state: str, allowed: Sequence[bool] | None = None) -> int:
        """Index of the best allowed action; ties go to the lowest index."""
        q = self.q(state)
        if allowed is not None:
            q = np.where(np.asarray(allowed, bool), q, -np.inf)
        return int(np.argmax(q))

    def copy(self) -> "QTable":
        return QTable(self.actions, {k: v.copy() for k, v in self.values.items()}, self.initial)

    def to_json(self) -> dict:
        return {"actions": list(self.actions), "initial": self.initial,
                "values": {k: [float(x) for x in v] for k, v in sorted(self.values.items())}}

    @classmethod
    def from_json(cls, data: dict) -> "QTable":
        actions = tuple(data["actions"])
        values = {}
        for key, row in data["values"].items():
            if len(row) != len(actions):
                raise ValueError(f"state {key!r} has {len(row)} values for {len(actions)} actions")
            values[key] = np.asarray(row, dtype=float)
        return cls(actions, values, float(data.get("initial", 0.0)))


def epsilon_greedy(q_values: np.ndarray, epsilon: float, rng: np.random.Generator,
                   allowed: Sequence[bool] | None = None) -> int:
    """Epsilon-greedy choice: with probability epsilon a uniformly random allowed
    action, otherwise a greedy one (ties broken uniformly at random)."""
    q = np.asarray(q_values, dtype=float)
    mask = np.ones(q.shape, bool) if allowed is None else np.asarray(allowed, bool)
    if not mask.any():
        raise ValueError("no allowed action")
    candidates = np.flatnonzero(mask)
    if rng.random() < epsilon:
        return int(rng.choice(candidates))
    best = q[candidates].max()
    ties = candidates[q[candidates] == best]
    return int(ties[0] if len(ties) == 1 else rng.choice(ties))
