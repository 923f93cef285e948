"""Memory of one sampled-world run against its number of actions (issue 19, point 6).

Each size runs in a fresh process (`python -m bench.bench_memory --child PATH N`),
so its peak resident set (`ru_maxrss`) is its own. Two figures per size, above the
process's peak after a 10-action warm-up run (imports, one Diagram built):

* `trial`: the trial itself (the simulation and its per-step record, kept as
  `StepColumns`: a fixed ~65 B per action for three behaviours);
* `run`: the trial plus what `reproduce` does after it: `summarise` (whose
  per-step curves are part of summary.json), the `trials.npz` bytes, the figures
  and the whole result folder written.

Paths: `diagram` is the Drake Diagram every run uses
(`diagrams.sampled_exploration.run_trial`, about 1.3 ms per action on an idle
core); `records` is the fastest faithful path for the sizes the Diagram cannot
reach on a shared machine: the same record keeping (`StepColumns` fed one
`StepRecord` per action) and everything after it, with seeded draws in place of
the simulation, whose own memory does not grow with the actions (compare the
Diagram's `trial` rows). `plain` (`bench.plain_loop`) is kept for a reader with
an idle machine. DEFAULT = False: run with `--only memory`.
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
SIZES = {"diagram": (10 ** 4, 10 ** 5), "records": (10 ** 4, 10 ** 5, 10 ** 6)}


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
    import numpy as np

    from dexter_drake.app.figures import figures
    from dexter_drake.app.metrics import summarise
    from dexter_drake.app.result_folder import write_run
    from dexter_drake.app.run_config import prepare
    from dexter_drake.app.trial_task import Task, run_task
    from dexter_drake.atomic_io import npz_bytes
    from dexter_drake.scenario import resolve_scenario

    def trial(spec):
        if path == "diagram":
            return run_task(Task("sampled", spec, 0))
        if path == "records":
            return _synthetic_trial(spec.actions, len(spec.config.actions))
        from bench.plain_loop import run_trial_plain

        r = run_trial_plain(spec.scenario, spec.calibration, spec.config, spec.model_config, spec.seed, 0,
                            spec.actions)
        n = r["change"].shape[1]
        return {"action": r["action"], "success": np.zeros(actions, bool), "reward": r["reward"],
                "change": r["change"], "predicates": np.zeros((actions, n), np.int64),
                "first_quiescence_execution": r["first_quiescence_execution"],
                "first_quiescence_step": r["first_quiescence_execution"],
                "settled_quiescence_execution": r["last_quiescence_execution"],
                "executions": r["executions"]}

    def after(p, result):
        summary = summarise("table", "sampled", 0, p.spec.actions, p.names, [result])
        stack = {k: v[None] for k, v in result.items()}
        files = {"trials.npz": npz_bytes(action_names=np.array(p.names), **stack),
                 **figures(summary, stack["reward"])}
        with tempfile.TemporaryDirectory() as out:
            write_run(Path(out) / "table", files, summary)

    warm = prepare("table", resolve_scenario("table"), "table", 0, 10)
    after(warm, trial(warm.spec))  # imports (matplotlib too) and one of everything
    base = _peak_mb()
    p = prepare("table", resolve_scenario("table"), "table", 0, actions)
    start = time.perf_counter()
    result = trial(p.spec)
    seconds = time.perf_counter() - start
    after_trial = _peak_mb()
    after(p, result)
    return {"path": path, "actions": actions, "seconds": round(seconds, 1),
            "trial_mb": round(after_trial - base, 1), "run_mb": round(_peak_mb() - base, 1)}


def run(quick: bool) -> list[dict]:
    rows = []
    for path, sizes in SIZES.items():
        for actions in sizes[:1] if quick else sizes:
            out = subprocess.run([sys.executable, "-m", "bench.bench_memory", "--child", path, str(actions)],
                                 capture_output=True, text=True, check=True)
            m = json.loads(out.stdout.strip().splitlines()[-1])
            for key in ("trial_mb", "run_mb"):
                rows.append({"name": f"{path} 10^{len(str(actions)) - 1} actions, {key[:-3]} "
                                     f"({m['seconds']} s)",
                             "value": m[key], "unit": "MB above warm-up peak",
                             "target": "<< 1.36 kB x actions (before)"})
            print(json.dumps(m), file=sys.stderr, flush=True)
    return rows


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        print(json.dumps(_child(sys.argv[2], int(sys.argv[3]))))
    else:
        sys.exit("run through bench.run: python -m bench.run --only memory")
