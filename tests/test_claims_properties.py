"""The paper's claims as properties over seeds (the fast path: the plain loop, equal to the Diagram
step for step, tests/test_exploration_loop.py), on the docs' held-out seeds 0-19: the orderings the
docs report as reproduced hold in at least 18 of 20 seeds, and every claim the committed docs mark
"reproduced" keeps that verdict when rerun."""

import json
from pathlib import Path

import pytest

from dexter_drake.app.claims import run_claims
from dexter_drake.app.run_config import EXPERIMENTS

SEEDS = list(range(20))
COMMITTED = Path(__file__).resolve().parents[1] / "docs" / "results" / "claims" / "held-out" / "claims.json"


@pytest.fixture(scope="module")
def claims():
    rows = run_claims(EXPERIMENTS, SEEDS, "sampled", 25, 100, jobs=2, show_progress=False)["claims"]
    return {r["id"]: r for r in rows}


@pytest.mark.parametrize("claim_id", ["three.order", "novel.novelty", "novel.surprise"])
def test_ordering_holds_in_at_least_18_of_20_seeds(claims, claim_id):
    row = claims[claim_id]
    assert row["seeds"] == 20 and row["seeds_holding"] >= 18, row
    assert row["p_raw"] < 0.01 and row["ci_low"] > 0.0, row


def test_claims_marked_reproduced_in_the_docs_keep_that_verdict(claims):
    committed = json.loads(COMMITTED.read_text())
    reproduced = [r["id"] for r in committed if r["verdict"] == "reproduced"]
    assert len(reproduced) >= 5, "the committed held-out run reproduces fewer claims than the docs say"
    assert [i for i in reproduced if claims[i]["verdict"] != "reproduced"] == []
