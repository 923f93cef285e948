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
import math
import threading
from typing import Sequence

import numpy as np

from dexter_drake.state_layout import StateLayout, pack_rows, row_blocks, unpack_rows


def rng_stream(seed: int, *keys: int) -> np.random.Generator:
    """A generator determined by `seed` and integer `keys` (e.g. trial, step, purpose).

    Exactly `np.random.default_rng(np.random.SeedSequence([seed, *keys]))`, bit for
    bit, but faster: the SeedSequence hashes of 8 consecutive trials (the first key) by
    128 consecutive steps (the second) are computed at once in numpy (`seed_words`) and cached,
    and the PCG64 is seeded from those words. Keys outside [0, 2^32) go the slow way.
    """
    block = _block_of(seed, keys)
    if block is None:
        return np.random.default_rng(np.random.SeedSequence([int(seed), *map(int, keys)]))
    return np.random.Generator(np.random.PCG64(_Words(block[0][int(keys[0]) % _TRIALS, int(keys[1]) % _BLOCK])))


def _block_of(seed: int, keys: tuple) -> tuple[np.ndarray, np.ndarray] | None:
    """The cached (seed words, PCG64 states) block holding stream (seed, *keys), made if need
    be; None for keys the blocks do not cover (fewer than two, or outside [0, 2^32))."""
    try:  # a block already made (its keys were checked then)
        return _BLOCKS[(seed, keys[0] // _TRIALS, keys[1] // _BLOCK, keys[2:])]
    except (KeyError, IndexError, TypeError):
        pass
    if not (len(keys) >= 2 and 0 <= seed <= _M32 and 0 <= min(keys) and max(keys) <= _M32):
        return None
    trial, step = int(keys[0]), int(keys[1])
    tail = tuple(map(int, keys[2:]))
    words = _seed_block(int(seed), trial - trial % _TRIALS, step - step % _BLOCK, tail)
    if len(_BLOCKS) >= 256:
        _BLOCKS.clear()
    block = _BLOCKS[(int(seed), trial // _TRIALS, step // _BLOCK, tail)] = (words, _state_block(words))
    return block


class ReusedStream:
    """One Generator, moved in place onto `rng_stream(seed, *keys)`'s stream by `at`.

    Constructing a PCG64 and its Generator is most of what a short stream costs (about
    3 µs against 0.6 µs for setting a state); the sampled step opens about seven streams.
    `at` instead writes the stream's initial PCG64 state (`pcg64_states`, computed per
    cached block) into this object's own PCG64, and clears its buffered 32-bit half, so
    the draws that follow are bit for bit those of a fresh `rng_stream(seed, *keys)`.
    The Generator returned is valid until the next `at` on the same object: use one
    object per purpose and draw at once. Where the PCG64's memory is not laid out as
    numpy 1.17 to 2.x lay it out (checked against its public `state` when made), or for
    keys outside the cached blocks, `at` returns a fresh `rng_stream` instead.
    """

    def __init__(self):
        self._bits = np.random.PCG64(0)
        self._generator = np.random.Generator(self._bits)
        self._state, self._flags = _state_views(self._bits)

    def at(self, seed: int, *keys: int) -> np.random.Generator:
        """The Generator, positioned at the start of stream (seed, *keys)."""
        if self._state is None:
            return rng_stream(seed, *keys)
        try:  # `_block_of`'s lookup inlined: this runs several times a sampled step
            row = _BLOCKS[(seed, keys[0] // _TRIALS, keys[1] // _BLOCK, keys[2:])][1][
                keys[0] % _TRIALS, keys[1] % _BLOCK]
        except (KeyError, IndexError, TypeError):
            block = _block_of(seed, keys)
            if block is None:
                return rng_stream(seed, *keys)
            row = block[1][int(keys[0]) % _TRIALS, int(keys[1]) % _BLOCK]
        self._state[:] = row
        self._flags[0] = 0  # has_uint32: no buffered half of an earlier 64-bit draw
        return self._generator


def _state_views(bits: np.random.PCG64) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Writable views of `bits`' 128-bit state and increment (4 uint64, low word first) and of
    its (has_uint32, uinteger) pair, or (None, None) unless both are where numpy keeps them:
    `pcg64_state` = {pcg64_random_t *pcg_state; int has_uint32; uint32_t uinteger}, inside the
    PCG64 object, holding the values its public `state` reports (probed with distinct values)."""
    try:
        import ctypes
        import sys

        address = int(bits.ctypes.state_address)
        low, high = id(bits), id(bits) + sys.getsizeof(bits)
        if not low <= address <= high - 16:
            return None, None
        pointer = ctypes.c_void_p.from_address(address).value or 0
        if not low <= pointer <= high - 32:
            return None, None
        state = np.ctypeslib.as_array((ctypes.c_uint64 * 4).from_address(pointer))
        flags = np.ctypeslib.as_array((ctypes.c_uint32 * 2).from_address(address + 8))
        probe_state, probe_inc = (0x0123456789ABCDEF << 64) | 0xFEDCBA9876543210, (0x1111 << 64) | 0x2223
        bits.state = {"bit_generator": "PCG64", "state": {"state": probe_state, "inc": probe_inc},
                      "has_uint32": 1, "uinteger": 0x89ABCDEF}
        want = [probe_state & _M64, probe_state >> 64, probe_inc & _M64, probe_inc >> 64]
        if state.tolist() != want or flags.tolist() != [1, 0x89ABCDEF]:
            return None, None
        return state, flags
    except Exception:  # any other layout or platform: the construction path
        return None, None


#: (seed, trial // _TRIALS, step // _BLOCK, tail) -> its (`_seed_block`, `_state_block`), the
#: blocks in use.
_BLOCKS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


_M32 = 0xFFFFFFFF
_M64 = 0xFFFFFFFFFFFFFFFF
_BLOCK = 128  # steps per cached block of seed words (a trial of 100 actions: one block)
_TRIALS = 8  # trials per cached block (hashing 8 x 128 rows costs about what 64 rows do)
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
        return self.words  # read-only (a cached block's row): PCG64 only reads it


def seed_words(entropy: np.ndarray) -> np.ndarray:
    """SeedSequence(row).generate_state(4, uint64) for each row of 32-bit words, (m, 4).

    numpy's algorithm (hashmix into a pool of 4 words, mix every pair, mix in the remaining
    entropy, then draw the state), vectorised over rows in uint32 arrays (their products and
    differences wrap modulo 2^32 as the algorithm's do). The hash constant of each hashmix
    call is known in advance (it only advances), so the calls that read the same word (a
    source word hashed for each of the other pool words, an entropy word for each pool word,
    the state's eight outputs) run as one operation over a stack of rows.
    """
    ent = np.asarray(entropy, dtype=np.uint64).astype(np.uint32)
    m, length = ent.shape
    xor, mult = _hash_constants(max(length, _POOL))
    shift = np.uint32(16)

    def hashmix(values, k, calls):  # calls k .. k + calls - 1 of the sequence, a row each
        v = values ^ xor[k:k + calls]  # (a single row of values broadcasts to every call)
        v *= mult[k:k + calls]
        v ^= v >> shift
        return v

    left, right = np.uint32(_MIX_L), np.uint32(_MIX_R)

    def mix(x, y):
        r = left * x
        r -= right * y
        r ^= r >> shift
        return r

    pool = np.zeros((_POOL, m), np.uint32)
    pool[:min(length, _POOL)] = ent[:, :_POOL].T
    pool = hashmix(pool, 0, _POOL)
    k = _POOL
    for src in range(_POOL):  # every other pool word mixed with this one, hashed once per target
        others = [d for d in range(_POOL) if d != src]
        pool[others] = mix(pool[others], hashmix(pool[src], k, _POOL - 1))
        k += _POOL - 1
    for src in range(_POOL, length):  # the remaining entropy, mixed into every pool word
        pool = mix(pool, hashmix(ent[:, src], k, _POOL))
        k += _POOL
    out = pool[[i % _POOL for i in range(2 * _POOL)]] ^ _STATE_XOR
    out *= _STATE_MULT
    out ^= out >> shift
    return np.ascontiguousarray(out.T).view("<u8").astype(np.uint64)


@functools.lru_cache(maxsize=None)
def _hash_constants(length: int) -> tuple[np.ndarray, np.ndarray]:
    """Per hashmix call k of a SeedSequence of `length` >= 4 entropy words, the constant it
    XORs in and the one it multiplies by ((calls, 1) uint32 columns): h_0 = INIT_A,
    h_(k+1) = h_k * MULT_A; call k uses h_k, then h_(k+1)."""
    calls = _POOL + _POOL * (_POOL - 1) + _POOL * (length - _POOL)
    h = [_INIT_A]
    for _ in range(calls):
        h.append((h[-1] * _MULT_A) & _M32)
    column = (lambda v: np.array(v, np.uint32).reshape(-1, 1))
    return column(h[:-1]), column(h[1:])


def _state_constants() -> tuple[np.ndarray, np.ndarray]:
    """generate_state's constants for its 8 outputs: XOR with h_i, multiply by h_(i+1) (h_0 = INIT_B)."""
    h = [_INIT_B]
    for _ in range(2 * _POOL):
        h.append((h[-1] * _MULT_B) & _M32)
    return np.array(h[:-1], np.uint32).reshape(-1, 1), np.array(h[1:], np.uint32).reshape(-1, 1)


_STATE_XOR, _STATE_MULT = _state_constants()


@functools.lru_cache(maxsize=256)
def _seed_block(seed: int, first_trial: int, first_step: int, tail: tuple[int, ...]) -> np.ndarray:
    """seed_words of (seed, first_trial + i, first_step + j, *tail), (_TRIALS, _BLOCK, 4), read-only."""
    trials = np.repeat(np.arange(first_trial, first_trial + _TRIALS, dtype=np.uint64), _BLOCK)
    steps = np.tile(np.arange(first_step, first_step + _BLOCK, dtype=np.uint64), _TRIALS)
    m = _TRIALS * _BLOCK
    rows = np.column_stack([np.full(m, seed, np.uint64), trials, steps]
                           + [np.full(m, k, np.uint64) for k in tail])
    words = seed_words(rows).reshape(_TRIALS, _BLOCK, 4)
    words.flags.writeable = False
    return words


#: PCG64's multiplier (numpy/random/src/pcg64: PCG_DEFAULT_MULTIPLIER_128), high and low words.
_PCG_MULT_HIGH, _PCG_MULT_LOW = 0x2360ED051FC65DA4, 0x4385DF649FCCF645


def pcg64_states(words: np.ndarray) -> np.ndarray:
    """The initial PCG64 (state, increment) that seed words give, (m, 4) uint64, each 128-bit
    number low word first: PCG64(words[i]) holds these after its construction.

    numpy seeds PCG64 from 4 words (s_hi, s_lo, i_hi, i_lo) by pcg_setseq_128_srandom_r:
    inc = (i << 1) | 1, state = 0, one LCG step, state += s, one LCG step; that is
    state = (inc + s) * MULT + inc modulo 2^128. Here in uint64 arrays (wrapping modulo 2^64)
    with explicit carries, the 128-bit product's high word from 32-bit halves.
    """
    w = np.asarray(words, dtype=np.uint64).reshape(-1, 4)
    one, shift = np.uint64(1), np.uint64(63)
    inc_high = (w[:, 2] << one) | (w[:, 3] >> shift)
    inc_low = (w[:, 3] << one) | one
    a_low = inc_low + w[:, 1]
    a_high = inc_high + w[:, 0] + (a_low < inc_low).astype(np.uint64)
    m_low, m_high = np.uint64(_PCG_MULT_LOW), np.uint64(_PCG_MULT_HIGH)
    b_low = a_low * m_low
    b_high = a_high * m_low + a_low * m_high + _high_word(a_low, _PCG_MULT_LOW)
    state_low = b_low + inc_low
    state_high = b_high + inc_high + (state_low < b_low).astype(np.uint64)
    return np.column_stack([state_low, state_high, inc_low, inc_high])


def _high_word(x: np.ndarray, y: int) -> np.ndarray:
    """The high 64 bits of the 128-bit products x * y (x uint64 array, y a 64-bit constant)."""
    half, mask = np.uint64(32), np.uint64(_M32)
    x0, x1 = x & mask, x >> half
    y0, y1 = np.uint64(y & _M32), np.uint64(y >> 32)
    p00, p01, p10, p11 = x0 * y0, x0 * y1, x1 * y0, x1 * y1
    middle = (p00 >> half) + (p01 & mask) + (p10 & mask)
    return p11 + (p01 >> half) + (p10 >> half) + (middle >> half)


def pcg64_outputs(states: np.ndarray, count: int) -> np.ndarray:
    """The first `count` 64-bit outputs of PCG64 streams starting at `states` ((m, 4) uint64,
    `pcg64_states`' layout), (m, count) uint64.

    Each output advances the 128-bit LCG (state = state * MULT + inc modulo 2^128) and is
    XSL-RR of the new state: its high and low words XORed, rotated right by its top 6 bits.
    """
    s = np.asarray(states, dtype=np.uint64).reshape(-1, 4)
    low, high, inc_low, inc_high = (s[:, i].copy() for i in range(4))
    m_low, m_high = np.uint64(_PCG_MULT_LOW), np.uint64(_PCG_MULT_HIGH)
    out = np.empty((s.shape[0], count), np.uint64)
    for j in range(count):
        product_low = low * m_low
        product_high = high * m_low + low * m_high + _high_word(low, _PCG_MULT_LOW)
        low = product_low + inc_low
        high = product_high + inc_high + (low < product_low).astype(np.uint64)
        value, rotation = high ^ low, high >> np.uint64(58)
        out[:, j] = (value >> rotation) | (value << ((np.uint64(64) - rotation) & np.uint64(63)))
    return out


def pcg64_uniforms(states: np.ndarray, count: int) -> np.ndarray:
    """The first `count` numbers `Generator.random()` draws from PCG64 streams starting at
    `states` ((m, 4) uint64, `pcg64_states`' layout), (m, count) float64: each output's top
    53 bits times 2^-53 (numpy's next_double), exact in float64."""
    return (pcg64_outputs(states, count) >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def pcg64_normals(states: np.ndarray, count: int) -> np.ndarray:
    """The first `count` numbers `Generator.standard_normal` draws from PCG64 streams starting
    at `states` ((m, 4) uint64), (m, count) float64.

    numpy's ziggurat: an output r gives the layer i = r & 255, the sign bit 8 and the 52 bits
    a = r >> 9; while a < k_i (99 % of draws) the normal is +-a w_i, one output a draw
    (`_ziggurat_layers` probes w and k from numpy's own generator). A stream with a draw
    beyond that fast path is drawn by a Generator positioned on it, as is every stream when
    the layers could not be probed.
    """
    s = np.asarray(states, dtype=np.uint64).reshape(-1, 4)
    layers = _ziggurat_layers()
    if layers is None:
        return _drawn_normals(s, np.arange(s.shape[0]), count, np.empty((s.shape[0], count)))
    out, fast = _fast_normals(pcg64_outputs(s, count), *layers)
    return _drawn_normals(s, np.flatnonzero(~fast.all(axis=1)), count, out)


def _fast_normals(r: np.ndarray, w: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the ziggurat's fast-path normal of each PCG64 output in `r`, whether it is on that
    path): layer i = r & 255, sign bit 8, a = r >> 9 (52 bits); +-a w_i where a < k_i."""
    layer = (r & np.uint64(0xFF)).astype(np.intp)
    a = (r >> np.uint64(9)) & np.uint64(0xFFFFFFFFFFFFF)
    out = a.astype(np.float64) * w[layer]
    np.negative(out, out=out, where=((r >> np.uint64(8)) & np.uint64(1)).astype(bool))
    return out, a < k[layer]


def _drawn_normals(states: np.ndarray, rows: np.ndarray, count: int, out: np.ndarray) -> np.ndarray:
    """`out` with `rows` replaced by `count` standard normals drawn from their streams."""
    stream = ReusedStream()
    for i in rows.tolist():
        if stream._state is None:  # no writable state: through the public one
            low, high, inc_low, inc_high = states[i].tolist()
            bits = np.random.PCG64()
            bits.state = {"bit_generator": "PCG64", "has_uint32": 0, "uinteger": 0,
                          "state": {"state": (high << 64) | low, "inc": (inc_high << 64) | inc_low}}
            out[i] = np.random.Generator(bits).standard_normal(count)
        else:
            stream._state[:] = states[i]
            stream._flags[0] = 0
            out[i] = stream._generator.standard_normal(count)
    return out


@functools.lru_cache(maxsize=None)
def _ziggurat_layers() -> tuple[np.ndarray, np.ndarray] | None:
    """numpy's double ziggurat layers, probed once: per layer i, w_i (the draw of a = 1) and
    k_i (the least a that leaves the fast path, found by bisection), each probe one draw from a
    PCG64 state whose next output is chosen (the state before the LCG step that gives high
    word 0, low word r: XSL-RR's output r). None unless the result reproduces
    `Generator.standard_normal` on random streams, bit for bit (or the state cannot be written)."""
    stream = ReusedStream()
    state, flags, generator = stream._state, stream._flags, stream._generator
    if state is None:
        return None
    multiplier = (_PCG_MULT_HIGH << 64) | _PCG_MULT_LOW
    inverse = pow(multiplier, -1, 1 << 128)

    def one_output(r: int) -> tuple[float, bool]:  # (the draw, whether it used one output only)
        before = ((r - 1) * inverse) % (1 << 128)  # increment 1
        state[:] = [before & _M64, before >> 64, 1, 0]
        flags[0] = 0
        x = generator.standard_normal()
        return x, state.tolist() == [r, 0, 1, 0]

    w, k = np.full(256, np.nan), np.zeros(256, np.uint64)
    for i in range(256):
        x, fast = one_output(i | (1 << 9))
        if not fast:  # k_i <= 1: a = 0 must leave the fast path too
            if one_output(i)[1]:
                return None
            continue
        w[i] = x
        low, high = 1, 1 << 52  # fast at low; high: the first a that is not (or none below 2^52)
        while high - low > 1:
            middle = (low + high) // 2
            low, high = (middle, high) if one_output(i | (middle << 9))[1] else (low, middle)
        k[i] = high
    w.flags.writeable = k.flags.writeable = False
    check = pcg64_states(seed_words(np.arange(256, dtype=np.uint64).reshape(64, 4)))
    want = _drawn_normals(check, np.arange(64), 24, np.empty((64, 24)))
    got, fast = _fast_normals(pcg64_outputs(check, 24), w, k)
    fast = np.logical_and.accumulate(fast, axis=1)
    if not fast.any() or not np.array_equal(got[fast], want[fast]):
        return None
    return w, k


def first_uniforms(seed: int, trial: int, first_step: int, steps: int, count: int, *tail: int) -> list[list[float]]:
    """`rng_stream(seed, trial, k, *tail).random(count).tolist()` for the `steps` steps k from
    `first_step`, which lie in one cached block (128 steps from a multiple of 128): made once
    per block for every stream in it (`pcg64_uniforms`), no Generator constructed."""
    table = _first_draws(pcg64_uniforms, seed, trial, first_step, steps, count, tail)
    if table is None:
        return [rng_stream(seed, trial, first_step + j, *tail).random(count).tolist() for j in range(steps)]
    return table.tolist()


def first_normals(seed: int, trial: int, first_step: int, steps: int, count: int, *tail: int) -> np.ndarray:
    """`rng_stream(seed, trial, k, *tail).standard_normal(count)` for the `steps` steps k from
    `first_step`, (steps, count), read-only: made once per cached block for every stream in it
    (`pcg64_normals`) when the steps lie in one."""
    table = _first_draws(pcg64_normals, seed, trial, first_step, steps, count, tail)
    if table is None:
        return np.array([rng_stream(seed, trial, first_step + j, *tail).standard_normal(count) for j in range(steps)])
    return table


def _first_draws(draws, seed: int, trial: int, first_step: int, steps: int, count: int,
                 tail: tuple) -> np.ndarray | None:
    """Rows first_step .. of `draws(states, count)` over the cached block of streams (seed, trial,
    k, *tail), the block's table made once; None when the steps are not in one block."""
    block = _block_of(seed, (trial, first_step, *tail))
    s = first_step % _BLOCK
    if block is None or s + steps > _BLOCK:
        return None
    key = (draws, seed, trial // _TRIALS, first_step // _BLOCK, tuple(tail), count)
    table = _FIRST_DRAWS.get(key)
    if table is None:
        if len(_FIRST_DRAWS) >= 64:
            _FIRST_DRAWS.clear()
        table = _FIRST_DRAWS[key] = draws(block[1], count).reshape(_TRIALS, _BLOCK, count)
        table.flags.writeable = False
    return table[trial % _TRIALS, s:s + steps]


#: (draws, seed, trial // _TRIALS, step // _BLOCK, tail, count) -> that block's table of draws.
_FIRST_DRAWS: dict[tuple, np.ndarray] = {}


def _state_block(words: np.ndarray) -> np.ndarray:
    """`pcg64_states` of a cached block of seed words, in the block's shape, read-only."""
    out = pcg64_states(words).reshape(words.shape)
    out.flags.writeable = False
    return out


_THREAD = threading.local()


def rng_draws(seed: int, *keys: int) -> np.random.Generator:
    """`rng_stream(seed, *keys)` for draws made at once: this thread's one `ReusedStream`
    positioned there, valid until the thread's next `rng_draws` call."""
    stream = getattr(_THREAD, "stream", None)
    if stream is None:
        stream = _THREAD.stream = ReusedStream()
    return stream.at(seed, *keys)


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
               learning_rate: float, discount: float, copy_row: bool = False) -> float:
        """One Q-learning backup in place; `next_state=None` is terminal. Returns the TD error.

        `copy_row`: write a fresh copy of the row (it may be shared with another table's
        copy, see `ExplorerState.next_state`).
        """
        if not math.isfinite(reward):
            raise ValueError(f"non-finite reward {reward} for {state!r}, action {action}")
        row = self.values.get(state)
        if row is None:
            row = self.values[state] = np.full(len(self.actions), self.initial)
        elif copy_row:
            row = self.values[state] = row.copy()
        if next_state is None:
            bootstrap = 0.0
        else:
            following = self.values.get(next_state)
            if following is None:
                best = float(self.initial)
            else:
                values = following.tolist()
                best = max(values) if not math.isnan(sum(values)) else float(following.max())
            bootstrap = discount * best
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
    if allowed is None:  # every action allowed: the same draws, in Python floats
        values = q_values.tolist() if isinstance(q_values, np.ndarray) else [float(v) for v in q_values]
        if rng.random() < epsilon:
            return uniform_pick(rng, range(len(values)))
        if not math.isnan(sum(values)):  # (a NaN value: numpy's reading below, no ties, an error)
            best = max(values)
            ties = [i for i, v in enumerate(values) if v == best]
            return ties[0] if len(ties) == 1 else uniform_pick(rng, ties)
        q = np.asarray(values, dtype=float)
        ties = np.flatnonzero(q == q.max())
        return int(ties[0] if len(ties) == 1 else uniform_pick(rng, ties))
    q = np.asarray(q_values, dtype=float)
    mask = np.asarray(allowed, bool)
    if not mask.any():
        raise ValueError("no allowed action")
    candidates = np.flatnonzero(mask)
    if rng.random() < epsilon:
        return int(uniform_pick(rng, candidates))
    best = q[candidates].max()
    ties = candidates[q[candidates] == best]
    return int(ties[0] if len(ties) == 1 else uniform_pick(rng, ties))


def uniform_pick(rng: np.random.Generator, options: Sequence):
    """`rng.choice(options)` for a sequence, the same draw bit for bit (an unweighted choice
    with replacement is `options[rng.integers(0, len(options))]`; tested) without
    `Generator.choice`'s argument handling, which costs ten integer draws. Empty: ValueError."""
    return options[int(rng.integers(0, len(options)))]


# ---------------------------------------------------------------------------
# A Q table as numeric state (Drake discrete state of the learners).
#
# The states of an MDP over n predicates are the 4^n strings over "X-01"; state
# index = the string read as a base-4 number, first predicate most significant,
# digits X=0, "-"=1, 0=2, 1=3 (so indices sort like the keys). A table over R
# state rows (4^n predicate states, or any fixed list of keys) is the blocks
# `<block>_initial` (scalar: the value of an unvisited entry), `<block>_row`
# (R presence flags: the state has a row, as `QTable.values` has a key) and
# `<block>` (R x actions, row-major; absent rows are 0).

_DIGITS = {"X": 0, "-": 1, "0": 2, "1": 3}
_SYMBOLS = "X-01"


def state_count(n_predicates: int) -> int:
    """Number of predicate states over `n_predicates` predicates (4^n)."""
    return 4 ** int(n_predicates)


def state_index(key: str) -> int:
    """Index of a state key such as "0X-" in the numeric layout; KeyError on a bad symbol."""
    index = 0
    for s in key:
        index = 4 * index + _DIGITS[s]
    return index


@functools.lru_cache(maxsize=4096)
def state_of_index(index: int, n_predicates: int) -> str:
    """Inverse of `state_index` for states of `n_predicates` predicates."""
    symbols = []
    for _ in range(n_predicates):
        index, digit = divmod(int(index), 4)
        symbols.append(_SYMBOLS[digit])
    return "".join(reversed(symbols))


@functools.lru_cache(maxsize=None)
def predicate_state_keys(n_predicates: int) -> tuple[str, ...]:
    """Every state key over `n_predicates` predicates, in index order."""
    return tuple(state_of_index(i, n_predicates) for i in range(state_count(n_predicates)))


def qtable_blocks(rows: int, n_actions: int, block: str = "q") -> tuple:
    """The layout blocks of a Q table with `rows` state rows and `n_actions` actions."""
    return ((f"{block}_initial", ()),) + row_blocks(block, rows, n_actions)


def pack_qtable(layout: StateLayout, vector: np.ndarray, table: QTable, keys: Sequence[str],
                block: str = "q") -> None:
    """Writes `table` into its blocks of `vector` (in place), row i holding state `keys[i]`;
    KeyError on a state that is not in `keys`."""
    layout.set(vector, f"{block}_initial", table.initial)
    index = key_index(tuple(keys))
    pack_rows(layout, vector, block, {index[key]: row for key, row in table.values.items()})


def unpack_qtable(layout: StateLayout, vector, actions: Sequence[str], keys: Sequence[str],
                  block: str = "q") -> QTable:
    """The QTable held in its blocks of `vector` (rows in layout order)."""
    values = {keys[i]: row for i, row in unpack_rows(layout, vector, block).items()}
    return QTable(tuple(actions), values, layout.scalar(vector, f"{block}_initial"))


@functools.lru_cache(maxsize=64)
def key_index(keys: tuple[str, ...]) -> dict[str, int]:
    """Row index of each state key of a table laid out over `keys` (made once per key list)."""
    return {key: i for i, key in enumerate(keys)}
