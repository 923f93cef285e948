"""The trial runner's costs (issue 16): overhead per task of each executor, 2 workers
against 1 on robot trials, and resuming a killed run.

* overhead per task: tiny sampled tasks (5 actions) run in this process, through the
  local pool and through a Dask LocalCluster on 127.0.0.1; a short robot trial in this
  process and on a one-worker LocalCluster. Overhead = wall per task through the
  executor minus wall per task in this process, start-up of the executor excluded
  (reported on its own row).
* 2 workers vs 1: the same robot trials with `--jobs 1` and `--jobs 2` (local pool) and
  on a two-worker LocalCluster.
* resume after a kill: `reproduce` in a subprocess, SIGKILLed once `kill_after` trials
  are in its trial store; the rerun of the same command; trials kept, trials lost (in
  flight), time to finish, and whether the results equal an uninterrupted run's.

The machine these figures come from is shared (2 cores, several jobs at once): every
wall time is noisy, ratios taken in the same run are the figures to read.

    python -m bench.run --only sweeps [--quick]
    python -m bench.bench_sweeps resume --mode physics --trials 4 --actions 10 --jobs 2 --kill-after 2
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dexter_drake.app.run_config import prepare
from dexter_drake.app.runner import Runner, RunnerOptions
from dexter_drake.app.trial_store import FOLDER, TrialStore
from dexter_drake.app.trial_task import Task, code_version, run_task
from dexter_drake.scenario import resolve_scenario, shipped_scenario_path

ROOT = Path(__file__).resolve().parents[1]


def _spec(actions: int, experiment: str = "three-objects", seed: int = 0):
    return prepare(experiment, resolve_scenario(experiment), str(shipped_scenario_path(experiment)), seed,
                   actions).spec


def _wall(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _have_dask() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def overhead_rows(kind: str, tasks: list[Task], executors: list[tuple[str, int]]) -> list[dict]:
    """Wall per task in this process and through each (executor, jobs); start-up apart."""
    code = code_version()
    run_task(tasks[0], code)  # warm: imports and first-build caches
    inline = _wall(lambda: [run_task(t, code) for t in tasks]) / len(tasks)
    rows = [{"name": f"{kind}: wall per task in this process", "value": inline, "unit": "s"}]
    for executor, jobs in executors:
        options = RunnerOptions(executor=executor, jobs=jobs, quiet=True)
        with Runner(options) as runner:
            start = _wall(lambda: runner.run(tasks[:jobs]))  # starts the executor's workers, warms them
            per = _wall(lambda: runner.run(tasks)) / len(tasks)
        name = f"{kind}: {executor} x{jobs}"
        rows.append({"name": f"{name}: start-up (workers + first task each)", "value": start, "unit": "s"})
        rows.append({"name": f"{name}: wall per task", "value": per, "unit": "s"})
        if jobs == 1:
            rows.append({"name": f"{name}: overhead per task", "value": per - inline, "unit": "s",
                         "baseline": inline, "ratio": per / inline})
        else:
            rows.append({"name": f"{name}: speed-up over in-process", "value": inline / per, "unit": "x",
                         "baseline": inline, "ratio": inline / per})
    return rows


def store_rows(tasks: list[Task]) -> list[dict]:
    """Time to write and to read one trial store entry."""
    code = code_version()
    results = [run_task(t, code) for t in tasks]
    with tempfile.TemporaryDirectory() as tmp:
        store = TrialStore(tmp)
        keys = [t.key(code) for t in tasks]
        put = _wall(lambda: [store.put(k, r, t.description()) for k, r, t in zip(keys, results, tasks)])
        get = _wall(lambda: [store.get(k) for k in keys])
        size = np.mean([store.path(k).stat().st_size for k in keys])
    return [{"name": "trial store: write one entry", "value": put / len(tasks), "unit": "s"},
            {"name": "trial store: read one entry", "value": get / len(tasks), "unit": "s"},
            {"name": f"trial store: entry size ({tasks[0].kind}, {tasks[0].actions} actions)", "value": float(size),
             "unit": "bytes"}]


def workers_rows(actions: int, trials: int) -> list[dict]:
    """The same robot trials with 1 and 2 workers (local pool, dask LocalCluster)."""
    spec = _spec(actions)
    tasks = [Task("physics", spec, t) for t in range(trials)]
    times, outs = {}, {}
    runs = [("local", 1), ("local", 2)] + ([("dask", 2)] if _have_dask() else [])
    for executor, jobs in runs:
        with Runner(RunnerOptions(executor=executor, jobs=jobs, quiet=True)) as runner:
            t0 = time.perf_counter()
            outs[executor, jobs] = runner.run(tasks)
            times[executor, jobs] = time.perf_counter() - t0
    same = all(np.array_equal(a[k], b[k]) for (a, b) in zip(outs["local", 1], outs["local", 2])
               for k in a if k != "physics")
    rows = [{"name": f"robot: {trials} trials x {actions} actions, local x1 (start-up included)",
             "value": times["local", 1], "unit": "s"},
            {"name": "robot: local x2 speed-up over x1", "value": times["local", 1] / times["local", 2], "unit": "x",
             "baseline": times["local", 1], "ratio": times["local", 1] / times["local", 2], "target": "<= 2"},
            {"name": "robot: x1 and x2 give equal trial arrays", "value": bool(same), "unit": ""}]
    if ("dask", 2) in times:
        rows.append({"name": "robot: dask x2 speed-up over local x1", "value": times["local", 1] / times["dask", 2],
                     "unit": "x", "baseline": times["local", 1], "ratio": times["local", 1] / times["dask", 2]})
    return rows


def resume_after_kill(mode: str, experiment: str, trials: int, actions: int, jobs: int, kill_after: int,
                      folder: Path, nice: int = 10, log=None) -> dict:
    """Kills `reproduce` once `kill_after` trials are stored, reruns it, and runs it whole.

    Returns the figures: trials kept at the kill, trials recomputed by the rerun, wall
    times, and whether the rerun's results equal the uninterrupted run's (trials.npz
    arrays, and summary.json less the wall-clock fields of the robot costs).
    """
    argv = ["nice", "-n", str(nice), sys.executable, "-m", "dexter_drake.app.cli", "reproduce",
            "--experiment", experiment, "--mode", mode, "--trials", str(trials), "--actions", str(actions),
            "--jobs", str(jobs)]
    killed, whole = folder / "killed", folder / "whole"
    log = log or sys.stderr
    print("$", " ".join(argv[3:]), "--out", killed, file=log, flush=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv + ["--out", str(killed)], cwd=ROOT, stderr=log)
    store = killed / FOLDER
    while proc.poll() is None and len(TrialStore(store).keys()) < kill_after:
        time.sleep(0.2)
    if proc.poll() is not None:
        raise RuntimeError("the run ended before it was killed")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    to_kill = time.perf_counter() - t0
    kept = len(TrialStore(store).keys())
    print(f"# SIGKILL after {to_kill:.1f} s: {kept} trials in the store", file=log, flush=True)
    print("$", " ".join(argv[3:]), "--out", killed, "   # the same command again", file=log, flush=True)
    t0 = time.perf_counter()
    subprocess.run(argv + ["--out", str(killed)], cwd=ROOT, check=True, stderr=log)
    rerun = time.perf_counter() - t0
    print("$", " ".join(argv[3:]), "--out", whole, "   # uninterrupted", file=log, flush=True)
    t0 = time.perf_counter()
    subprocess.run(argv + ["--out", str(whole)], cwd=ROOT, check=True, stderr=log)
    uninterrupted = time.perf_counter() - t0
    a, b = np.load(killed / experiment / "trials.npz"), np.load(whole / experiment / "trials.npz")
    arrays_equal = sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
    sa, sb = (json.loads((f / experiment / "summary.json").read_text()) for f in (killed, whole))
    timing = ("wall_s", "wall_s_per_action", "real_time_factor")
    for s in (sa, sb):
        for k in timing:
            s.get("physics", {}).pop(k, None)
    bytes_equal = (killed / experiment / "summary.json").read_bytes() == (whole / experiment / "summary.json").read_bytes()
    return {"mode": mode, "experiment": experiment, "trials": trials, "actions": actions, "jobs": jobs,
            "kill_after_s": round(to_kill, 1), "trials_kept": kept, "trials_recomputed": trials - kept,
            "rerun_s": round(rerun, 1), "uninterrupted_s": round(uninterrupted, 1),
            "trials_npz_equal": bool(arrays_equal), "summary_equal_but_wall_clock": sa == sb,
            "summary_bytes_equal": bool(bytes_equal)}


def resume_rows(result: dict) -> list[dict]:
    what = f"resume ({result['mode']}, {result['trials']} trials x {result['actions']} actions, x{result['jobs']})"
    return [{"name": f"{what}: trials kept at the kill", "value": result["trials_kept"], "unit": "trials"},
            {"name": f"{what}: trials recomputed by the rerun", "value": result["trials_recomputed"], "unit": "trials"},
            {"name": f"{what}: rerun wall time", "value": result["rerun_s"], "unit": "s",
             "baseline": result["uninterrupted_s"], "ratio": result["rerun_s"] / result["uninterrupted_s"]},
            {"name": f"{what}: results equal an uninterrupted run's", "value": result["trials_npz_equal"]
             and result["summary_equal_but_wall_clock"], "unit": ""}]


def run(quick: bool) -> list[dict]:
    """Every figure of the module docstring (quick: fewer and shorter tasks)."""
    load = os.getloadavg()[0]
    executors = [("local", 2)] + ([("dask", 1), ("dask", 2)] if _have_dask() else [])
    sampled = [Task("sampled", _spec(5), t) for t in range(40 if quick else 200)]
    rows = overhead_rows("sampled 5-action task", sampled, executors)
    rows += store_rows(sampled[:20])
    robot_actions = 1 if quick else 2
    robot = [Task("physics", _spec(robot_actions), t) for t in range(2)]
    rows += overhead_rows(f"robot {robot_actions}-action trial", robot, [("dask", 1)] if _have_dask() else [])
    rows += workers_rows(actions=1 if quick else 3, trials=2 if quick else 4)
    with tempfile.TemporaryDirectory() as tmp:
        rows += resume_rows(resume_after_kill("sampled", "three-objects", 60, 30, 2, 10, Path(tmp),
                                              log=open(os.devnull, "w")))
    rows.append({"name": "machine load average (1 min) at the start, at the end", "unit": "",
                 "value": f"{load:.1f}, {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Resume a killed reproduce run (issue 16's check).")
    sub = p.add_subparsers(dest="what", required=True)
    r = sub.add_parser("resume")
    r.add_argument("--mode", default="physics")
    r.add_argument("--experiment", default="three-objects")
    r.add_argument("--trials", type=int, default=4)
    r.add_argument("--actions", type=int, default=10)
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument("--kill-after", type=int, default=2)
    r.add_argument("--folder", type=Path, required=True)
    args = p.parse_args(argv)
    result = resume_after_kill(args.mode, args.experiment, args.trials, args.actions, args.jobs, args.kill_after,
                               args.folder)
    print(json.dumps(result, indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
