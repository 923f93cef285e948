"""Physics mode against the sampled world: do the paper's orderings survive the robot?

Runs every experiment in physics mode (5 trials of 100 actions, `--jobs 2`: about
80 minutes on the 2-core machine) and in the sampled world (25 trials), and reports
per experiment the orderings of `dexter_drake.app.report.orderings` and whether the two
worlds agree on each (1 yes, 0 no, None undefined in one of them), with the physics
run's cost. `--quick` runs 1 physics trial of 10 actions per experiment (orderings
from so short a run mean little; it checks the plumbing).

Not part of a plain `make bench` (too long): `python -m bench.run --only orderings`.
`DEXTER_BENCH_PHYSICS=FOLDER` reads an existing `reproduce --mode physics --out
FOLDER` run instead of running one (its trials and actions are reported).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

#: bench.run leaves this one out unless it is named with --only.
DEFAULT = False

TRIALS, ACTIONS, SAMPLED_TRIALS = 5, 100, 25


def run(quick: bool = False) -> list[dict]:
    from dexter_drake.app.report import load_summaries, orderings, orderings_agree
    from dexter_drake.app.reproduce import reproduce
    from dexter_drake.app.run_config import EXPERIMENTS

    trials, actions = (1, 10) if quick else (TRIALS, ACTIONS)
    experiments = list(EXPERIMENTS)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        given = os.environ.get("DEXTER_BENCH_PHYSICS")
        start = time.perf_counter()
        if given:
            physics = load_summaries(given, "DEXTER_BENCH_PHYSICS")
        else:
            reproduce(experiments, "physics", trials, actions, jobs=2, out=Path(tmp) / "physics",
                      show_progress=False)
            physics = load_summaries(Path(tmp) / "physics", "physics")
        wall = time.perf_counter() - start
        experiments = [e for e in experiments if e in physics]
        first = physics[experiments[0]]
        sampled = reproduce(experiments, "sampled", SAMPLED_TRIALS, first["actions"], first["seed"], jobs=2,
                            show_progress=False)
    if not given:
        rows.append({"name": "physics run wall time (--jobs 2)", "value": round(wall, 1), "unit": "s"})
    for exp in experiments:
        ph, sa = physics[exp], sampled[exp]
        rows.append({"name": f"{exp}: physics trials x actions", "value": f"{ph['trials']} x {ph['actions']}",
                     "unit": ""})
        rows.append({"name": f"{exp}: physics wall per action", "value": ph["physics"]["wall_s_per_action"],
                     "unit": "s"})
        o_ph, o_sa = orderings(exp, ph), orderings(exp, sa)
        for key, same in orderings_agree(exp, ph, sa).items():
            rows.append({"name": f"{exp}: {key} agrees (physics {o_ph[key]}, sampled {o_sa[key]})",
                         "value": None if same is None else int(same), "unit": "", "target": "1"})
    return rows
