"""Tabular Q-learning: the backup checked by hand on a two-state example."""

import numpy as np
import pytest

from dexter_drake.qlearning import QTable, epsilon_greedy, rng_stream, uniform_pick


def test_two_state_backup_by_hand():
    dut = QTable(actions=("go", "stay"))
    # s0 --go--> s1, reward 1; alpha 0.5, gamma 0.9; Q(s1) = 0 so target is 1.
    assert dut.update("s0", 0, 1.0, "s1", 0.5, 0.9) == pytest.approx(1.0)
    assert dut.q("s0") == pytest.approx([0.5, 0.0])
    # s1 --stay--> s0, reward 0: target = 0.9 * max Q(s0) = 0.45.
    dut.update("s1", 1, 0.0, "s0", 0.5, 0.9)
    assert dut.q("s1") == pytest.approx([0.0, 0.225])
    # Terminal transition ignores the bootstrap.
    dut.update("s0", 0, 1.0, None, 0.5, 0.9)
    assert dut.q("s0")[0] == pytest.approx(0.75)


def test_json_round_trip_and_mismatch():
    dut = QTable(actions=("a", "b"))
    dut.update("0-", 1, 2.0, None, 1.0, 0.0)
    again = QTable.from_json(dut.to_json())
    assert again.q("0-") == pytest.approx([0.0, 2.0])
    bad = dut.to_json()
    bad["values"]["0-"] = [1.0]
    with pytest.raises(ValueError, match="0-"):
        QTable.from_json(bad)


def test_epsilon_greedy_is_greedy_at_zero_and_respects_the_mask():
    rng = rng_stream(1, 2)
    q = np.array([0.0, 3.0, 1.0])
    assert all(epsilon_greedy(q, 0.0, rng) == 1 for _ in range(20))
    assert all(epsilon_greedy(q, 0.0, rng, allowed=[True, False, True]) == 2 for _ in range(20))
    picks = [epsilon_greedy(q, 1.0, rng) for _ in range(3000)]
    assert np.bincount(picks, minlength=3) / 3000 == pytest.approx([1 / 3] * 3, abs=0.04)


def test_rng_stream_is_reproducible():
    assert rng_stream(7, 1, 2).random() == rng_stream(7, 1, 2).random()
    assert rng_stream(7, 1, 2).random() != rng_stream(7, 1, 3).random()


def test_rng_stream_is_numpys_seed_sequence_bit_for_bit():
    """The cached, vectorised seeding equals default_rng(SeedSequence(keys)) for every key shape."""
    import numpy as np

    from dexter_drake.qlearning import rng_stream

    keys = np.random.default_rng(3)
    for _ in range(400):
        length = int(keys.integers(1, 8))
        high = 2 ** 33 if keys.random() < 0.2 else 300  # some keys beyond 32 bits: the slow path
        k = [int(x) for x in keys.integers(0, high, length)]
        want = np.random.default_rng(np.random.SeedSequence(k)).random(4)
        np.testing.assert_array_equal(rng_stream(*k).random(4), want, err_msg=str(k))
    # Steps in different cache blocks and the same block give independent streams.
    assert rng_stream(0, 1, 63, 5).random() != rng_stream(0, 1, 64, 5).random()


def test_uniform_pick_is_generator_choice_bit_for_bit():
    """epsilon_greedy's ties and exploration draw as Generator.choice does, and leave the stream
    where choice leaves it."""
    for seed in range(300):
        for options in ([5], [0, 3], [2, 1, 0], list(range(7)), np.array([4, 9, 1, 6])):
            a, b = np.random.default_rng(seed), np.random.default_rng(seed)
            assert uniform_pick(a, options) == b.choice(options)
            assert a.random() == b.random()
    with pytest.raises(ValueError):
        uniform_pick(np.random.default_rng(0), [])


def test_pcg64_states_are_what_pcg64_seeds_itself_to():
    """The vectorised 128-bit seeding equals PCG64's own, on random words and the extremes
    (every carry of the 128-bit sums and of the product's high word)."""
    from dexter_drake.qlearning import _Words, pcg64_states

    words = np.random.default_rng(1).integers(0, 2 ** 64, (300, 4), dtype=np.uint64, endpoint=False)
    words[0], words[1], words[2] = 2 ** 64 - 1, 0, [2 ** 64 - 1, 2 ** 64 - 1, 0, 2 ** 63]
    states = pcg64_states(words)
    for row, got in zip(words, states.tolist()):
        want = np.random.PCG64(_Words(row)).state["state"]
        low = 2 ** 64 - 1
        assert got == [want["state"] & low, want["state"] >> 64, want["inc"] & low, want["inc"] >> 64]


def test_reused_stream_draws_as_a_fresh_seed_sequence_stream():
    """A ReusedStream moved from stream to stream gives each stream's draws bit for bit, also
    after a draw that left half of a 64-bit output buffered (float32 and uint32 draws)."""
    from dexter_drake.qlearning import ReusedStream, rng_draws

    stream = ReusedStream()
    assert stream._state is not None  # the fast path is what is tested (numpy 2's layout)
    keys = np.random.default_rng(5)
    for _ in range(600):
        high = 2 ** 32 if keys.random() < 0.3 else 300
        k = [int(x) for x in keys.integers(0, high, int(keys.integers(2, 6)))]
        for g in (stream.at(*k), rng_draws(*k)):
            want = np.random.default_rng(np.random.SeedSequence(k))
            assert g.random(dtype=np.float32) == want.random(dtype=np.float32)  # leaves a half buffered
            assert g.integers(0, 3) == want.integers(0, 3)
            assert g.standard_normal(3).tolist() == want.standard_normal(3).tolist()
            assert g.random(2).tolist() == want.random(2).tolist()
            g.random(dtype=np.float32)  # the next `at` must not see this buffered half


def test_first_normals_are_the_generators_standard_normals_bit_for_bit():
    """The normals computed from the cached PCG64 states (numpy's ziggurat fast path, its layers
    probed from numpy; a stream off it drawn by a Generator) are each stream's
    Generator.standard_normal draws, in and beyond the cached blocks."""
    from dexter_drake.qlearning import _ziggurat_layers, first_normals, pcg64_normals, pcg64_states, seed_words

    assert _ziggurat_layers() is not None  # the fast path is what is tested (numpy 2's generator)
    keys = np.random.default_rng(8)
    for case in range(120):
        seed = int(keys.integers(0, 2 ** 32 if case % 4 == 0 else 50))
        trial = int(keys.integers(0, 2 ** 32 if case % 5 == 0 else 20))
        step = int(keys.integers(0, 300)) // 8 * 8
        tail = tuple(int(v) for v in keys.integers(0, 30, int(keys.integers(0, 3))))
        count = int(keys.integers(1, 30))
        got = first_normals(seed, trial, step, 8, count, *tail)
        want = [np.random.default_rng(np.random.SeedSequence([seed, trial, step + j, *tail])).standard_normal(count)
                for j in range(8)]
        assert got.tolist() == np.array(want).tolist(), case
    far = first_normals(1, 2 ** 33, 5, 1, 2, 12)  # keys beyond the blocks: the Generator's own
    assert far.tolist() == [np.random.default_rng(np.random.SeedSequence([1, 2 ** 33, 5, 12])).standard_normal(2).tolist()]
    # Many streams of 40 draws: most leave the fast path somewhere (drawn by a Generator), and
    # those that do not are computed; both equal the Generator's.
    states = pcg64_states(seed_words(np.arange(2000, dtype=np.uint64).reshape(500, 4)))
    from dexter_drake.qlearning import ReusedStream

    stream = ReusedStream()
    for i, row in enumerate(pcg64_normals(states, 40)):
        stream._state[:] = states[i]
        stream._flags[0] = 0
        assert row.tolist() == stream._generator.standard_normal(40).tolist()


def test_first_uniforms_are_the_generators_random_draws_bit_for_bit():
    """The uniforms computed from the cached PCG64 states (the LCG step and XSL-RR output in
    uint64 arrays) are each stream's Generator.random draws, in and beyond the cached blocks."""
    from dexter_drake.qlearning import first_uniforms

    keys = np.random.default_rng(3)
    for case in range(200):
        seed = int(keys.integers(0, 2 ** 32 if case % 4 == 0 else 50))
        trial, step = int(keys.integers(0, 40)), int(keys.integers(0, 300)) // 8 * 8
        tail = tuple(int(x) for x in keys.integers(0, 30, int(keys.integers(0, 3))))
        count = int(keys.integers(1, 5))
        want = [np.random.default_rng(np.random.SeedSequence([seed, trial, step + j, *tail])).random(count).tolist()
                for j in range(8)]
        assert first_uniforms(seed, trial, step, 8, count, *tail) == want, case
    far = [np.random.default_rng(np.random.SeedSequence([1, 2 ** 33, 5, 12])).random(2).tolist()]
    assert first_uniforms(1, 2 ** 33, 5, 1, 2, 12) == far  # keys beyond the blocks: the Generator's own
