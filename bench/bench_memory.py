"""Memory of one sampled-world run against its number of actions (issue 19, point 6).

Each size runs in a fresh process (`python -m bench.bench_memory --child PATH N`),
so its peak resident set (`ru_maxrss`) is its own. Three figures per size, above the
process's peak after a 10-action warm-up run (imports, one Diagram built, one
folder written):

* `trial`: the trial itself (the simulation and its per-step record,
  `StepColumns`: 65 B an action for three behaviours);
* `store`: the trial plus its entry in the trial store (`trial_store`: encoded
  and read back, as the runner does with every result);
* `run`: all of that plus what `reproduce._finish` does after it: `summarise`
  (curves in chunks, binned above `step_curves.MAX_CURVE_POINTS` actions),
  `trials.npz` streamed, the figures and the whole result folder written.

Paths: `diagram` is the Drake Diagram every run uses
(`diagrams.sampled_exploration.run_trial`, about 1.3 ms per action on an idle
core); `records` is the fastest faithful path for the sizes the Diagram cannot
reach on a shared machine: the same record keeping (`StepColumns` fed one
`StepRecord` per action) and
everything after it, with seeded draws in place of the simulation, whose own
memory does not grow with the actions (compare the Diagram's `trial` rows).
DEFAULT = False: run with `--only memory`.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DEFAULT = False
SIZES = {"records": (10 ** 4, 10 ** 5, 10 ** 6), "diagram": (10 ** 4, 10 ** 5)}


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _synthetic_trial(actions: int, n: int) -> dict:
    """A trial's result made by the record keeping of `run_trial` (`StepColumns` fed one
    StepRecord per action) from seeded draws instead of the simulation."""
    import numpy as np

    from dexter_drake.exploration import StepRecord
    from dexter_drake.step_columns import StepColumns

    rng = np.random.default_rng(0)
    cols = StepColumns(actions, n)
    for k in range(actions):
        a = int(rng.integers(n + 1))
        cols.append(StepRecord(k, a, bool(a < n), float(rng.random()), rng.random(n),
                               tuple(int(x) for x in rng.integers(0, 2, n)), 0))
    return {**cols.arrays(), "first_quiescence_execution": np.full(n, 3), "first_quiescence_step": np.full(n, 5),
            "settled_quiescence_execution": np.full(n, 3), "executions": np.full(n + 1, actions // (n + 1)),
            "rejected_updates": np.zeros(n, np.int64)}


def _child(path: str, actions: int) -> dict:
    from dexter_drake.app.reproduce import _finish
    from dexter_drake.app.run_config import prepare
    from dexter_drake.app.trial_store import TrialStore
    from dexter_drake.app.trial_task import Task, run_task
    from dexter_drake.scenario import resolve_scenario

    def run(p, out, marks):
        """What `reproduce` does for one sampled trial with --out: the trial, its trial-store
        entry (read back as the runner does), `_finish` (summary, trials.npz, figures, folder)."""
        task = Task("sampled", p.spec, 0)
        start = time.perf_counter()
        result = run_task(task) if path == "diagram" else _synthetic_trial(p.spec.actions, len(p.spec.config.actions))
        marks.append((time.perf_counter() - start, _peak_mb()))
        result = TrialStore.under(out).put(task.key(), result, task.description())
        marks.append((0.0, _peak_mb()))
        _finish(p, "sampled", [], [result], None, Path(out))

    with tempfile.TemporaryDirectory() as out:
        run(prepare("table", resolve_scenario("table"), "table", 0, 10), out, [])  # warm-up: one of everything
        base = _peak_mb()
        marks: list = []
        run(prepare("table", resolve_scenario("table"), "table", 0, actions), out, marks)
        npz_mb = (Path(out) / "table" / "trials.npz").stat().st_size / 1e6
    (seconds, after_trial), (_, after_store) = marks
    return {"path": path, "actions": actions, "seconds": round(seconds, 1),
            "trial_mb": round(after_trial - base, 1), "store_mb": round(after_store - base, 1),
            "run_mb": round(_peak_mb() - base, 1), "trials_npz_mb": round(npz_mb, 1)}


def run(quick: bool) -> list[dict]:
    rows = []
    for path, sizes in SIZES.items():
        for actions in sizes[:1] if quick else sizes:
            out = subprocess.run([sys.executable, "-m", "bench.bench_memory", "--child", path, str(actions)],
                                 capture_output=True, text=True, check=True)
            m = json.loads(out.stdout.strip().splitlines()[-1])
            for key in ("trial_mb", "store_mb", "run_mb"):
                rows.append({"name": f"{path} 10^{len(str(actions)) - 1} actions, {key[:-3]} "
                                     f"({m['seconds']} s)",
                             "value": m[key], "unit": "MB above warm-up peak",
                             "target": "flat in the actions (before: 1.36 kB x actions)"})
            rows.append({"name": f"{path} 10^{len(str(actions)) - 1} actions, trials.npz on disk",
                         "value": m["trials_npz_mb"], "unit": "MB", "target": "grows: the per-step data"})
            print(json.dumps(m), file=sys.stderr, flush=True)
    return rows


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        print(json.dumps(_child(sys.argv[2], int(sys.argv[3]))))
    else:
        sys.exit("run through bench.run: python -m bench.run --only memory")
