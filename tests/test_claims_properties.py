"""The paper's claims as properties over seeds (the fast path: the plain loop, equal to the Diagram
step for step, tests/test_exploration_loop.py): orderings hold in at least 9 of 10 seeds, and every
claim the committed docs mark "reproduced" keeps its direction on held-out seeds 0-9."""

import json
from pathlib import Path

import pytest

from dexter_drake.app.claims import run_claims
from dexter_drake.app.run_config import EXPERIMENTS

SEEDS = list(range(10))
COMMITTED = Path(__file__).resolve().parents[1] / "docs" / "results" / "claims" / "held-out" / "claims.json"


@pytest.fixture(scope="module")
def claims():
    rows = run_claims(EXPERIMENTS, SEEDS, "sampled", 25, 100, jobs=1, show_progress=False)["claims"]
    return {r["id"]: r for r in rows}


@pytest.mark.parametrize("claim_id", ["three.order", "three.engagement", "novel.novelty", "novel.surprise"])
def test_ordering_holds_in_at_least_9_of_10_seeds(claims, claim_id):
    row = claims[claim_id]
    assert row["seeds"] == 10 and row["seeds_holding"] >= 9, row
    assert row["p_raw"] < 0.01 and row["ci_low"] > 0.0, row


def test_claims_marked_reproduced_in_the_docs_keep_their_direction(claims):
    committed = json.loads(COMMITTED.read_text())
    reproduced = [r for r in committed if r["verdict"] == "reproduced"]
    assert reproduced, "the committed held-out run reproduces no claim"
    for r in reproduced:
        mine = claims[r["id"]]
        if r["p_value"] is not None:
            assert mine["p_raw"] < 0.01, (r["id"], mine["p_raw"])
        if r["paper"] is not None:  # the paper's value stays inside (overlaps) the interval
            lo, hi = (r["paper"], r["paper"]) if not isinstance(r["paper"], list) else r["paper"]
            assert lo <= mine["ci_high"] and hi >= mine["ci_low"], (r["id"], mine["ci_low"], mine["ci_high"])
