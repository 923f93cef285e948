"""Memory of one sampled-world run against its number of actions (issue 19, point 6).

Each size runs in a fresh process (`python -m bench.bench_memory --child PATH N`),
so its peak resident set (`ru_maxrss`) is its own. The run is what `reproduce
--out` does for one trial, in this process (`--jobs 1`): the trial runner
(`runner.Runner.run`: the trial, streaming its columns into the trial store's
folder once it is longer than `step_columns.CHUNK_ROWS` actions, then its entry
written and read back) and `reproduce._finish` (summary, trials.npz, figures, the
result folder). Three figures per size, in MB above the process's peak after a
10-action warm-up run that streamed (CHUNK_ROWS set to 4 for it: imports, a
Diagram built, an entry and a folder written):

* `trial`: the trial itself (the simulation and its per-step record, one chunk);
* `store`: plus its trial-store entry (the columns copied in, read back lazily);
* `run`: plus `reproduce._finish` after it.

and, per path, the growth of `run` in bytes per action between sizes.

Paths: `diagram` is the Drake Diagram every run uses
(`diagrams.sampled_exploration.run_trial`, about 0.5 ms per action); `plain` the
library's plain loop (`exploration_loop.run_trial_plain`, a `plain` task: the same
algorithm step for step, tests/test_exploration_loop.py, about 2.7x faster); `records`
the same record keeping and everything after it with seeded draws in place of the
simulation (`StepColumns` fed one `StepRecord` per action, streamed as a worker
streams), the fastest. DEFAULT = False: run with `--only memory`.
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
SIZES = {"records": (10 ** 4, 10 ** 5, 10 ** 6), "plain": (10 ** 4, 10 ** 5, 10 ** 6),
         "diagram": (10 ** 4, 10 ** 5, 10 ** 6)}
KINDS = {"records": "sampled", "plain": "plain", "diagram": "sampled"}


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _synthetic_task(task, code=None, on_step=None) -> dict:
    """`trial_task.run_task`'s result with seeded draws in place of the simulation: the
    trial's record kept as a worker keeps it (streamed into `columns_folder(task)`)."""
    import numpy as np

    from dexter_drake.app.trial_task import columns_folder
    from dexter_drake.exploration import StepRecord
    from dexter_drake.step_columns import StepColumns

    actions, n = task.actions, len(task.spec.config.actions)
    rng = np.random.default_rng(0)
    cols = StepColumns(actions, n, columns_folder(task), task.chunk_rows)
    for k in range(actions):
        a = int(rng.integers(n + 1))
        cols.append(StepRecord(k, a, bool(a < n), float(rng.random()), rng.random(n),
                               tuple(int(x) for x in rng.integers(0, 2, n)), 0))
    return {**cols.arrays(), "first_quiescence_execution": np.full(n, 3), "first_quiescence_step": np.full(n, 5),
            "settled_quiescence_execution": np.full(n, 3), "executions": np.full(n + 1, actions // (n + 1)),
            "rejected_updates": np.zeros(n, np.int64)}


def _child(path: str, actions: int) -> dict:
    from dexter_drake import step_columns
    from dexter_drake.app import runner as runner_module
    from dexter_drake.app import trial_store
    from dexter_drake.app.reproduce import _finish
    from dexter_drake.app.run_config import prepare
    from dexter_drake.app.runner import Runner, RunnerOptions
    from dexter_drake.app.trial_task import Task
    from dexter_drake.scenario import resolve_scenario

    if path == "records":
        runner_module.run_task = _synthetic_task
    marks: list = []
    put = trial_store.TrialStore.put

    def marked_put(self, *args):
        marks.append((time.perf_counter(), _peak_mb()))  # the trial done, its entry not yet written
        return put(self, *args)

    trial_store.TrialStore.put = marked_put

    def run(actions, out):
        """What `reproduce --out OUT --jobs 1` does for one trial."""
        p = prepare("table", resolve_scenario("table"), "table", 0, actions)
        with Runner(RunnerOptions(quiet=True), out) as runner:
            (result,) = runner.run([Task(KINDS[path], p.spec, 0)])
            marks.append((time.perf_counter(), _peak_mb()))
            _finish(p, "sampled", [], [result], None, Path(out))

    with tempfile.TemporaryDirectory() as out:
        chunk, step_columns.CHUNK_ROWS = step_columns.CHUNK_ROWS, 4
        run(10, out)  # warm-up: one of everything, streamed
        step_columns.CHUNK_ROWS = chunk
        base = _peak_mb()
        marks.clear()
        start = time.perf_counter()
        run(actions, out)
        npz_mb = (Path(out) / "table" / "trials.npz").stat().st_size / 1e6
    (done, after_trial), (_, after_store) = marks
    return {"path": path, "actions": actions, "seconds": round(done - start, 1),
            "trial_mb": round(after_trial - base, 1), "store_mb": round(after_store - base, 1),
            "run_mb": round(_peak_mb() - base, 1), "trials_npz_mb": round(npz_mb, 1)}


def _size(actions: int) -> str:
    return f"10^{len(str(actions)) - 1}"


def run(quick: bool) -> list[dict]:
    rows = []
    for path, sizes in SIZES.items():
        measured = []
        for actions in sizes[:1] if quick else sizes:
            out = subprocess.run([sys.executable, "-m", "bench.bench_memory", "--child", path, str(actions)],
                                 capture_output=True, text=True, check=True)
            m = json.loads(out.stdout.strip().splitlines()[-1])
            measured.append(m)
            for key in ("trial_mb", "store_mb", "run_mb"):
                rows.append({"name": f"{path} {_size(actions)} actions, {key[:-3]} ({m['seconds']} s)",
                             "value": m[key], "unit": "MB above warm-up peak",
                             "target": "flat in the actions (before: 1.36 kB x actions)"})
            rows.append({"name": f"{path} {_size(actions)} actions, trials.npz on disk",
                         "value": m["trials_npz_mb"], "unit": "MB", "target": "grows: the per-step data"})
            print(json.dumps(m), file=sys.stderr, flush=True)
        for a, b in zip(measured, measured[1:]):
            rows.append({"name": f"{path} run growth {_size(a['actions'])} -> {_size(b['actions'])} actions",
                         "value": round((b["run_mb"] - a["run_mb"]) * 2 ** 20 / (b["actions"] - a["actions"]), 2),
                         "unit": "B per action", "target": "~0 (before: 1.36 kB; last session: 117 B)"})
    return rows


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        print(json.dumps(_child(sys.argv[2], int(sys.argv[3]))))
    else:
        sys.exit("run through bench.run: python -m bench.run --only memory")
