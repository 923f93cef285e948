"""The trial runner (issue 16): executors give the same bytes, the trial store resumes a
killed run and recomputes only what it lacks, and the one progress display. Sampled world
only (tiny trials), so these run in seconds."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dexter_drake.app import cli
from dexter_drake.app import runner as runner_module
from dexter_drake.app.progress import Progress
from dexter_drake.app.reproduce import reproduce, run_prepared
from dexter_drake.app.run_config import prepare
from dexter_drake.app.runner import LocalExecutor, Runner, RunnerOptions
from dexter_drake.app.trial_store import FOLDER, TrialStore, decode, encode
from dexter_drake.app.trial_task import Task, code_version, run_task
from dexter_drake.scenario import resolve_scenario, shipped_scenario_path

ROOT = Path(__file__).resolve().parents[1]


def _prepared(name="novel-surprise", seed=11, actions=12, overrides=None):
    return prepare(name, resolve_scenario(name), str(shipped_scenario_path(name)), seed, actions,
                   overrides=overrides)


def _summary(out: Path, name="novel-surprise") -> bytes:
    return (out / name / "summary.json").read_bytes()


# -- keys --------------------------------------------------------------------

def test_key_changes_with_everything_that_changes_a_result_and_nothing_else():
    spec = _prepared().spec
    dut = Task("sampled", spec, 3)
    same = {dut.key(), Task("sampled", spec, 3, record="x.html").key(), Task("sampled", _prepared().spec, 3).key()}
    assert len(same) == 1
    others = [Task("physics", spec, 3), Task("sampled", spec, 4),
              Task("sampled", _prepared(seed=12).spec, 3), Task("sampled", _prepared(actions=13).spec, 3),
              Task("sampled", _prepared(overrides={"discount": "0.5"}).spec, 3),
              Task("sampled", _prepared(overrides={"epsilon": "0.2"}).spec, 3),
              Task("sampled", _prepared("three-objects").spec, 3)]
    keys = {t.key() for t in others}
    assert len(keys) == len(others) and dut.key() not in keys
    assert dut.key(code="another-code-version") != dut.key()
    assert len(code_version()) == 64


def test_a_worker_with_other_code_refuses_the_task():
    with pytest.raises(RuntimeError, match="code version"):
        run_task(Task("sampled", _prepared().spec, 0), code="0" * 64)


# -- the store ---------------------------------------------------------------

def _result():
    return {"reward": np.array([0.5, 0.25]), "action": np.array([1, 2], np.int64), "success": np.array([True, False]),
            "physics": {"outcomes": [{"context": [[1.0, None]]}], "wall_s": 1.5}}


def test_store_round_trip_and_entries_that_are_not_the_keys():
    key, other = "a" * 64, "b" * 64
    r = _result()
    back = decode(encode(key, r, {"task": 1}), key)
    for k in ("reward", "action", "success"):
        assert back[k].dtype == r[k].dtype
        np.testing.assert_array_equal(back[k], r[k])
    assert back["physics"] == r["physics"]
    assert decode(encode(key, r, {}), other) is None  # another key's entry is never reused
    data = encode(key, r, {})
    assert decode(data[: len(data) // 2], key) is None  # a torn entry is no entry
    assert decode(b"garbage", key) is None


def test_store_put_get_leftovers(tmp_path):
    dut = TrialStore.under(tmp_path)
    key = "c" * 64
    assert dut.get(key) is None
    dut.put(key, _result(), {})
    assert dut.get(key)["physics"]["wall_s"] == 1.5
    assert sorted(p.name for p in dut.folder.iterdir()) == [f"{key}.npz"]  # no temporary file left
    (dut.folder / f"{key}.npz").replace(dut.folder / f"{'d' * 64}.npz")  # an entry under another name
    assert TrialStore.under(tmp_path).get("d" * 64) is None
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    dead_tmp = dut.folder / f".{key}.npz.partial-{dead.pid}-0a1b2c3d_x.npz"  # atomic_io's temporary names
    live_tmp = dut.folder / f".{key}.npz.partial-{os.getpid()}-0a1b2c3d_y.npz"
    dead_tmp.write_bytes(b"half")
    live_tmp.write_bytes(b"mine, being written")
    reopened = TrialStore.under(tmp_path)
    assert reopened.removed_leftovers == 1
    assert live_tmp.exists() and not dead_tmp.exists()  # a live writer's file stays


# -- resume ------------------------------------------------------------------

def _bytes(summaries: dict) -> dict[str, str]:
    """Each summary as summary.json's text (`atomic_io.write_json`)."""
    return {k: json.dumps(v, indent=2, sort_keys=True, allow_nan=False) for k, v in summaries.items()}


def test_rerun_takes_stored_trials_and_recomputes_missing_damaged_and_fresh(tmp_path):
    out, whole = tmp_path / "out", tmp_path / "whole"
    prepared = _prepared(actions=8)

    def run(folder, p=prepared, **options):
        with Runner(RunnerOptions(quiet=True, **options), folder) as dut:
            summary = run_prepared([p], "sampled", 5, dut)
        return _bytes(summary), dut.stats[0]

    reference, _ = run(whole)
    tasks = [Task("sampled", prepared.spec, t) for t in range(5)]
    assert TrialStore.under(whole).keys() == {t.key() for t in tasks}
    # keep trials 0, 2 and 4; tear trial 2's entry; lose 1 and 3
    (out / FOLDER).mkdir(parents=True)
    for t in (0, 2, 4):
        name = f"{tasks[t].key()}.npz"
        (out / FOLDER / name).write_bytes((whole / FOLDER / name).read_bytes())
    torn = out / FOLDER / f"{tasks[2].key()}.npz"
    torn.write_bytes(torn.read_bytes()[:100])
    summary, stats = run(out)
    assert (stats.stored, stats.computed) == (2, 3) and summary == reference
    summary, stats = run(out)
    assert (stats.stored, stats.computed) == (5, 0) and summary == reference
    summary, stats = run(out, fresh=True)
    assert (stats.stored, stats.computed) == (0, 5) and summary == reference
    _, stats = run(out, _prepared(actions=8, overrides={"epsilon": "0.2"}))  # a changed option finds nothing
    assert (stats.stored, stats.computed) == (0, 5)


def test_sigkill_midway_loses_only_trials_in_flight_and_rerun_gives_the_same_bytes(tmp_path):
    """A real SIGKILL of `reproduce` while it stores trials; the rerun finishes the rest."""
    trials, out, whole = 30, tmp_path / "killed", tmp_path / "whole"
    argv = [sys.executable, "-m", "dexter_drake.app.cli", "reproduce", "--experiment", "novel-surprise",
            "--trials", str(trials), "--actions", "20", "--seed", "4", "--quiet"]
    proc = subprocess.Popen(argv + ["--out", str(out)], cwd=ROOT)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if len(TrialStore.under(out).keys()) >= 3:
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    kept = TrialStore.under(out)
    entries = kept.keys()
    assert 3 <= len(entries) < trials
    assert all(kept.get(k) is not None for k in entries)  # every entry is whole
    assert not (out / "novel-surprise" / "summary.json").exists()
    code = subprocess.run(argv + ["--out", str(out)], cwd=ROOT, capture_output=True)
    assert code.returncode == 0, code.stderr.decode()
    assert len(TrialStore.under(out).keys()) == trials
    assert not [p for p in (out / FOLDER).iterdir() if p.name.startswith(".")]  # killed writers' temps gone
    reproduce(["novel-surprise"], trials=trials, actions=20, seed=4, out=whole, options=RunnerOptions(quiet=True))
    assert _summary(out) == _summary(whole)
    a, b = np.load(out / "novel-surprise" / "trials.npz"), np.load(whole / "novel-surprise" / "trials.npz")
    for k in b.files:
        np.testing.assert_array_equal(a[k], b[k])


# -- executors ---------------------------------------------------------------

def test_local_pool_reports_actions_from_its_workers():
    spec = dataclasses.replace(_prepared(actions=40).spec)
    tasks = [Task("sampled", spec, t) for t in range(3)]
    steps, done = [], {}
    dut = LocalExecutor(jobs=2)
    try:
        dut.run(tasks, code_version(), lambda j, k: steps.append((j, k)), done.__setitem__)
    finally:
        dut.close()
    assert sorted(done) == [0, 1, 2]
    time.sleep(0.3)  # the relay thread has stopped; nothing more arrives
    assert {(j, 40) for j in range(3)} <= set(steps)


def test_dask_local_cluster_of_two_workers_gives_the_local_bytes(tmp_path):
    pytest.importorskip("distributed", reason="the optional extra [cluster] (dask distributed) is not installed")
    experiments = [_prepared(), _prepared("table")]
    with Runner(RunnerOptions(quiet=True)) as local:
        reference = _bytes(run_prepared(experiments, "sampled", 4, local))
    err = io.StringIO()
    with Runner(RunnerOptions(executor="dask", jobs=2), tmp_path, stream=err) as dut:
        summaries = _bytes(run_prepared(experiments, "sampled", 4, dut))
        workers = dut.executor().client.scheduler_info()["workers"].values()
        assert len(workers) == 2 and {w["host"] for w in workers} == {"127.0.0.1"}
        steps, done = [], {}  # the workers' progress reports reach the client
        tasks = [Task("sampled", experiments[0].spec, t) for t in (7, 8)]
        dut.executor().run(tasks, code_version(), lambda j, k: steps.append((j, k)), done.__setitem__)
        deadline = time.monotonic() + 10
        while {(0, 12), (1, 12)} - set(steps) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert sorted(done) == [0, 1] and {(0, 12), (1, 12)} <= set(steps)
    assert summaries == reference
    assert "8/8 trials" in err.getvalue().splitlines()[-1]


def test_core_never_imports_dask():
    code = ("import sys, dexter_drake.app.cli as c; c.build_parser(); "
            "import dexter_drake.app.reproduce, dexter_drake.app.runner; "
            "assert not [m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')]")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_dask_without_the_extra_is_one_line_exit_2(monkeypatch, capsys):
    real = runner_module.importlib.import_module

    def missing(name, *a):
        if name == "dexter_drake.app.runner_dask":
            raise ImportError("No module named 'distributed'")
        return real(name, *a)

    monkeypatch.setattr(runner_module.importlib, "import_module", missing)
    code = cli.main(["reproduce", "--experiment", "table", "--trials", "1", "--actions", "2", "--executor", "dask",
                     "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--executor" in err[0] and "[cluster]" in err[0]


@pytest.mark.parametrize("argv, option", [(["--jobs", "0"], "--jobs"), (["--scheduler", "tcp://x:1"], "--scheduler")])
def test_bad_runner_options_exit_2(argv, option, capsys):
    code = cli.main(["reproduce", "--experiment", "table", "--trials", "1", "--actions", "2", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and option in err[0]


# -- the progress display ----------------------------------------------------

class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_writes_whole_lines_when_not_a_terminal():
    err = io.StringIO()
    dut = Progress([10, 10, 10], "robot", stored={2}, stream=err, log_interval=0.0)
    dut.step(0, 3)
    dut.step(0, 2)  # a late report never moves it back
    dut.step(1, 5)
    dut.done(0)
    dut.done(1)
    dut.close()
    lines = err.getvalue().splitlines()
    assert "\r" not in err.getvalue()
    assert [ln.split("] ")[1].split("  ")[:2] for ln in lines] == [
        ["1/3 trials", "10/30 actions"], ["1/3 trials", "13/30 actions"], ["1/3 trials", "13/30 actions"],
        ["1/3 trials", "18/30 actions"], ["2/3 trials", "25/30 actions"], ["3/3 trials", "30/30 actions"]]
    assert "left 0:00:00" in lines[-1] and "(1 from the trial store)" in lines[-1]
    assert "left ?" in lines[0]


def test_progress_throttles_log_lines_but_keeps_the_last():
    err = io.StringIO()
    dut = Progress([5] * 50, "sampled", stream=err, log_interval=3600.0)
    for i in range(50):
        dut.done(i)
    dut.close()
    lines = err.getvalue().splitlines()
    assert len(lines) == 2 and "50/50 trials" in lines[-1] and "trials/s" in lines[-1]


def test_progress_on_a_terminal_redraws_one_line_and_quiet_draws_nothing():
    tty = _Terminal()
    dut = Progress([4, 4], "robot", stream=tty, tty_interval=0.0)
    dut.step(0, 1)
    dut.done(0)
    dut.done(1)
    dut.close()
    text = tty.getvalue()
    assert text.count("\r") == 5 and text.endswith("\n") and text.count("\n") == 1
    quiet = io.StringIO()
    q = Progress([4], "robot", stream=quiet, enabled=False)
    q.done(0)
    q.close()
    assert quiet.getvalue() == ""


def test_progress_rate_in_seconds_per_action_when_actions_are_slow(monkeypatch):
    now = [100.0]
    monkeypatch.setattr("dexter_drake.app.progress.time.perf_counter", lambda: now[0])
    err = io.StringIO()
    dut = Progress([10, 10], "robot", stream=err, log_interval=0.0)
    now[0] += 40.0
    dut.step(0, 4)  # 10 s per action; 16 actions left
    assert "10.0 s/action" in err.getvalue().splitlines()[-1]
    assert "left 0:02:40" in err.getvalue().splitlines()[-1]


def test_summary_json_is_unchanged_by_the_store(tmp_path):
    """Print-only runs (no store) and stored runs give the same summary."""
    printed = reproduce(["table"], trials=3, actions=8, seed=2, options=RunnerOptions(quiet=True))
    stored = reproduce(["table"], trials=3, actions=8, seed=2, out=tmp_path, options=RunnerOptions(quiet=True))
    for written in stored.values():  # what writing the result folder adds (app/result_folder.py)
        written.pop("files")
        written.pop("result_format_version")
    assert json.dumps(printed, sort_keys=True) == json.dumps(stored, sort_keys=True)


class _RecordingExecutor:
    """Runs tasks in this process in the order given, remembering that order."""

    shares_files = True

    def __init__(self):
        self.order: list[int] = []

    def run(self, tasks, code, on_step, on_done):
        for j, task in enumerate(tasks):
            self.order.append(task.trial)
            on_done(j, run_task(task, code))

    def close(self):
        pass


def test_costliest_tasks_start_first_and_results_stay_in_task_order():
    spec = _prepared(actions=4).spec
    costs = [1.0, None, 5.0, 3.0, 5.0]
    tasks = [Task("sampled", spec, t, cost=c) for t, c in enumerate(costs)]
    reference = [run_task(Task("sampled", spec, t)) for t in range(len(tasks))]
    dut = Runner(RunnerOptions(quiet=True))
    dut._executor = recording = _RecordingExecutor()
    results = dut.run(tasks)
    assert recording.order == [2, 4, 3, 0, 1]  # by cost, ties in task order, unknown last
    for got, want in zip(results, reference):
        np.testing.assert_array_equal(got["action"], want["action"])
    assert len({t.key() for t in tasks}) == len(tasks)
    assert tasks[2].key() == Task("sampled", spec, 2).key()  # the cost is not part of the key


def test_robot_trials_go_to_the_runner_with_their_experiments_costs(monkeypatch):
    from dexter_drake.app import run_config

    seen = []

    class Stop(Exception):
        pass

    def capture(self, tasks, label="trials"):
        seen.extend(tasks)
        raise Stop

    monkeypatch.setattr(Runner, "run", capture)
    prepared = [_prepared("table", actions=5), _prepared("novel-surprise", actions=5)]
    with pytest.raises(Stop), Runner(RunnerOptions(quiet=True)) as dut:
        run_prepared(prepared, "paper", 3, dut)
    assert [(t.kind, t.trial) for t in seen] == [("physics", 0), ("physics", 0)]
    assert [t.cost for t in seen] == [5 * run_config.ROBOT_CPU_PER_ACTION_S[e] for e in ("table", "novel-surprise")]
    assert run_config.robot_trial_cost("my-scenario", 10) == 10 * max(run_config.ROBOT_CPU_PER_ACTION_S.values())
