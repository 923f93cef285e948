"""Regression pin: exact per-step records of one sampled trial, as made at commit 3d93ec7.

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

ACTIONS = ("10000021222222301132222220022213223110323103200231322132310333333333333333333333333333"
           "13333333233333")
REWARDS = {0: "-0x1.999999999999ap-5", 5: "-0x1.0c578970d8928p-6", 17: "-0x1.999999999999ap-5",
           42: "-0x1.96c81c5441ddcp-5", 99: "0x0.0p+0"}
CHANGE_SUMS = ("0x1.b8ff04160113bp+0", "0x1.d7877c170bf86p-2", "0x1.6ed475e2530a7p+2")
DIGEST = "f0dcac2168e29b982829938d37dc9e6cf49744333aa9d1b7584a285083a5b821"


def test_three_objects_seed0_trial3_records_are_pinned():
    scenario = resolve_scenario("three-objects")
    config, model_config = explorer_config(scenario)
    r = run_trial_plain(scenario, paper_calibration(), config, model_config, 0, 3, 100)
    assert "".join(map(str, r["action"].tolist())) == ACTIONS
    assert {k: float(r["reward"][k]).hex() for k in REWARDS} == REWARDS
    assert tuple(float(x).hex() for x in r["change"].sum(axis=0)) == CHANGE_SUMS
    assert r["first_quiescence_step"].tolist() == [25, 35, 44]
    digest = hashlib.sha256(r["reward"].tobytes() + r["change"].tobytes() + r["action"].tobytes()).hexdigest()
    assert digest == DIGEST
