"""Regression pin: exact per-step records of one sampled trial, as made at commit 4dd0f61
(main before the speed-up, with the table-bounded relocation law).

The sampled step is tuned for speed (cached factorisations, fewer array operations); this pins
that the tuning changed no record bit. It is a snapshot by design (the properties of the
records are tested elsewhere): if a deliberate change to the algorithm moves these values,
regenerate them and say so in the commit.
"""

import hashlib

from bench.plain_loop import run_trial_plain
from dexter_drake.app.run_config import explorer_config
from dexter_drake.sampled_world import paper_calibration
from dexter_drake.scenario import resolve_scenario

ACTIONS = ("10000021111110322222222210011132111210321303100221303123001113203313333333333333333333"
           "33333333233333")
REWARDS = {0: "-0x1.999999999999ap-5", 5: "-0x1.1f3c7ac95a768p-7", 17: "0x1.5fe9313a02f33p-4",
           42: "-0x1.0978c9050acdap-5", 99: "0x0.0p+0"}
CHANGE_SUMS = ("0x1.35b532905fd7ap+1", "0x1.e2fc52fa3fd4ap+1", "0x1.5117c8d881203p+2")
DIGEST = "405f0d3b652f092ec52b92e333f2cda6cb89ffc1a33936f276783d993df0bff6"


def test_three_objects_seed0_trial3_records_are_pinned():
    scenario = resolve_scenario("three-objects")
    config, model_config = explorer_config(scenario)
    r = run_trial_plain(scenario, paper_calibration(), config, model_config, 0, 3, 100)
    assert "".join(map(str, r["action"].tolist())) == ACTIONS
    assert {k: float(r["reward"][k]).hex() for k in REWARDS} == REWARDS
    assert tuple(float(x).hex() for x in r["change"].sum(axis=0)) == CHANGE_SUMS
    assert r["first_quiescence_step"].tolist() == [42, 33, 35]
    digest = hashlib.sha256(r["reward"].tobytes() + r["change"].tobytes() + r["action"].tobytes()).hexdigest()
    assert digest == DIGEST


def test_rng_stream_is_numpys_seed_sequence_across_cached_blocks():
    """The cached seed words (8 trials x 128 steps a block) give numpy's streams exactly,
    at block edges and at the ends of the 32-bit key range."""
    import numpy as np

    from dexter_drake.qlearning import rng_stream

    for seed in (0, 2**32 - 1):
        for trial in (0, 7, 8, 2**32 - 1):
            for step in (0, 127, 128, 2**32 - 1):
                for tail in ((), (1,), (11, 2)):
                    expected = np.random.default_rng(np.random.SeedSequence([seed, trial, step, *tail]))
                    assert rng_stream(seed, trial, step, *tail).random(3).tolist() == expected.random(3).tolist()
