"""Bounded runs (issue 19, point 6): step records streamed to disk, summary curves in chunks and
binned for long runs, trials.npz streamed; short runs' bytes as before."""

import io
import json
import pickle
import zipfile

import numpy as np
import pytest

from dexter_drake import npz_stream, step_curves, step_columns
from dexter_drake.app import plot, reproduce
from dexter_drake.app.metrics import habituation_step, summarise
from dexter_drake.app.result_folder import verify_run
from dexter_drake.app.run_config import prepare
from dexter_drake.atomic_io import json_bytes
from dexter_drake.errors import ConfigError
from dexter_drake.exploration import StepRecord
from dexter_drake.scenario import resolve_scenario

NAMES = ("SEARCHTRACK(green)", "REACHTOUCH(green)", "NOOP")


def _trials(count: int, actions: int, seed: int = 0) -> list[dict]:
    """Trial results of the shapes `sampled_trial` returns, from seeded draws; rewards decay
    so that the run habituates part way through."""
    rng = np.random.default_rng(seed)
    decay = np.exp(-np.arange(actions) / max(1.0, actions / 5))
    return [{"action": rng.integers(0, 3, actions), "success": rng.random(actions) < 0.5,
             "reward": rng.random(actions) * decay, "change": rng.random((actions, 2)) * decay[:, None],
             "predicates": rng.integers(0, 2, (actions, 2)),
             "first_quiescence_execution": np.array([3, -1]), "first_quiescence_step": np.array([5, -1]),
             "settled_quiescence_execution": np.array([3, -1]), "executions": np.array([4, 5, 6]),
             "rejected_updates": np.zeros(2, np.int64)} for _ in range(count)]


def _as_today(results, actions):
    """The curves as summarise computed them before this change: whole stacked arrays."""
    rew = np.stack([r["reward"] for r in results])
    chg = np.stack([r["change"] for r in results])
    act = np.stack([r["action"] for r in results])
    rnd = lambda xs: [None if not np.isfinite(x) else round(float(x), 6) for x in xs]  # noqa: E731
    return {"mean_reward": rnd(rew.mean(axis=0)), "reward_std": rnd(rew.std(axis=0)),
            "mean_variance_change": {NAMES[i]: rnd(chg.mean(axis=0)[:, i]) for i in range(2)},
            "selection_rate": {NAMES[i]: rnd((act == i).mean(axis=0)) for i in range(3)},
            "habituation_step": habituation_step(rew.mean(axis=0))}


def test_an_unbinned_summary_is_todays_whatever_the_chunks(monkeypatch):
    results = _trials(7, 300)
    whole = summarise("table", "sampled", 0, 300, NAMES, results)
    monkeypatch.setattr(step_curves, "CHUNK_CELLS", 7 * 13)  # 13 actions a chunk: 24 chunks
    chunked = summarise("table", "sampled", 0, 300, NAMES, results)
    assert json_bytes(chunked) == json_bytes(whole)
    assert "curve_bin" not in whole
    for key, value in _as_today(results, 300).items():
        assert whole[key] == value, key


def test_a_long_runs_summary_is_binned_and_bounded():
    sizes = {}
    for actions in (10 ** 5, 4 * 10 ** 5):
        results = _trials(2, actions, seed=1)
        s = summarise("table", "sampled", 0, actions, NAMES, results)
        width = -(-actions // step_curves.MAX_CURVE_POINTS)
        assert s["curve_bin"] == width and len(s["mean_reward"]) == -(-actions // width)
        assert all(len(v) == len(s["mean_reward"]) for v in s["selection_rate"].values())
        per_step = np.stack([r["reward"] for r in results]).mean(axis=0)
        assert s["mean_reward"][1] == pytest.approx(per_step[width:2 * width].mean(), abs=1e-6)
        assert s["mean_reward"][-1] == pytest.approx(per_step[(len(s["mean_reward"]) - 1) * width:].mean(), abs=1e-6)
        assert s["habituation_step"] == habituation_step(per_step)  # exact, not binned
        sizes[actions] = len(json_bytes(s))
    assert sizes[4 * 10 ** 5] < 1.1 * sizes[10 ** 5] < 1.5e6


def test_the_npz_stream_is_numpys_archive_byte_for_byte(monkeypatch, tmp_path):
    monkeypatch.setattr(npz_stream, "CHUNK_BYTES", 1000)  # many chunks per member
    results = _trials(3, 2000)
    members = {"action_names": np.array(NAMES), **{k: [r[k] for r in results] for k in results[0]}}
    npz_stream.write_npz_stream(tmp_path / "a.npz", members)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, action_names=np.array(NAMES),
                        **{k: np.stack([r[k] for r in results]) for k in results[0]})
    assert (tmp_path / "a.npz").read_bytes() == buffer.getvalue()


def _records(actions, seed=0):
    rng = np.random.default_rng(seed)
    for k in range(actions):
        a = int(rng.integers(3))
        yield StepRecord(k, a, bool(a < 2), float(rng.random()), rng.random(2),
                         tuple(int(x) for x in rng.integers(0, 2, 2)), 0)


def test_step_columns_on_disk_hold_what_memory_holds(monkeypatch, tmp_path):
    monkeypatch.setattr(step_columns, "CHUNK_ROWS", 64)  # 1000 steps: 15 full chunks and a part
    memory, disk = step_columns.StepColumns(1000, 2), step_columns.StepColumns(1000, 2, tmp_path / "t")
    assert disk.action.shape == (64,)  # only a chunk is held
    for record in _records(1000):
        memory.append(record)
        disk.append(record)
    files = pickle.loads(pickle.dumps(disk.arrays()))  # as a worker hands them back
    for name, values in memory.arrays().items():
        column = files[name]
        assert isinstance(column, step_columns.ColumnFile) and column.shape == values.shape
        assert column.dtype == values.dtype and np.array_equal(np.asarray(column), values)
        assert np.array_equal(column[130:517], values[130:517]) and column[990:2000].shape[0] == 10
    with pytest.raises(IndexError):
        disk.append(next(_records(1)))


def _run(tmp_path, name, actions, trials=2):
    p = prepare("table", resolve_scenario("table"), "table", 0, actions)
    return reproduce.execute(p, "sampled", trials, 1, tmp_path / name, show_progress=False)


def test_a_trial_streamed_to_disk_records_what_one_in_memory_does(monkeypatch, tmp_path):
    from dexter_drake.app.run_files import write_trials_run
    from dexter_drake.app.trial_task import _arrays
    from dexter_drake.diagrams.sampled_exploration import run_trial

    monkeypatch.setattr(step_columns, "CHUNK_ROWS", 16)  # 40 actions: two full chunks and a part
    s = prepare("table", resolve_scenario("table"), "table", 0, 40).spec
    args = (s.scenario, s.calibration, s.config, s.model_config, s.seed, 1, 40)
    memory, disk = run_trial(*args), run_trial(*args, columns_folder=str(tmp_path / "steps"))
    assert isinstance(disk.reward, step_columns.ColumnFile)
    names = ("SEARCHTRACK(green)", "REACHTOUCH(green)", "NOOP")
    folders = {}
    for label, r in (("memory", memory), ("disk", disk)):
        result = _arrays(r) if label == "memory" else {**_arrays(disk), **{
            k: getattr(disk, k) for k in step_columns.COLUMNS}}  # the five columns read from their files
        summary = summarise("table", "sampled", 0, 40, names, [result])
        write_trials_run(tmp_path / label / "table", names, [result], summary)
        folders[label] = tmp_path / label / "table"
    for file in ("summary.json", "trials.npz", "fig_reward.png", "fig_variance_change.png", "fig_quiescence.png"):
        assert (folders["disk"] / file).read_bytes() == (folders["memory"] / file).read_bytes(), file
    assert sorted(p.name for p in (tmp_path / "disk").iterdir()) == ["table"]  # no scratch file left


def test_plot_redraws_a_binned_run(monkeypatch, tmp_path):
    monkeypatch.setattr(step_curves, "MAX_CURVE_POINTS", 20)  # 50 actions: bins of 3, 17 points
    summary = _run(tmp_path, "run", 50)
    assert summary["curve_bin"] == 3 and len(summary["mean_reward"]) == 17
    folder = tmp_path / "run" / "table"
    before = json.loads((folder / "summary.json").read_text())
    assert verify_run(folder) == []
    (folder / "fig_reward.png").unlink()
    written = plot.redraw(tmp_path / "run")
    assert {p.name for p in written} == {"fig_reward.png", "fig_variance_change.png", "fig_quiescence.png"}
    assert verify_run(folder) == [] and json.loads((folder / "summary.json").read_text()) == before


def test_habituation_is_exact_per_step_in_a_binned_run():
    results = _trials(2, 30_001, seed=2)
    for r in results:
        r["reward"] = np.full(30_001, 0.01)
    results[0]["reward"][20_000] = 1.0  # one step above the level, inside a bin of 4
    s = summarise("table", "sampled", 0, 30_001, NAMES, results)
    assert s["curve_bin"] == 4 and s["habituation_step"] == 20_001
    results[1]["reward"][-1] = 1.0  # the last step above: never habituated
    assert summarise("table", "sampled", 0, 30_001, NAMES, results)["habituation_step"] is None


def test_plot_refuses_a_binned_summary_that_does_not_fit(monkeypatch, tmp_path):
    monkeypatch.setattr(step_curves, "MAX_CURVE_POINTS", 20)
    _run(tmp_path, "run", 50)
    path = tmp_path / "run" / "table" / "summary.json"
    summary = json.loads(path.read_text())
    for bad in ({"curve_bin": 0}, {"curve_bin": "3"}, {"curve_bin": 2}):
        path.write_text(json.dumps({**summary, **bad}))
        with pytest.raises(ConfigError) as e:
            plot.load_run(path.parent)
        assert "summary.json" in str(e.value) and ("curve_bin" in str(e.value) or "mean_reward" in str(e.value))


# -- runs that stream: every trial longer than CHUNK_ROWS actions ---------------------------------

RESULT_FILES = ("summary.json", "trials.npz", "fig_reward.png", "fig_variance_change.png", "fig_quiescence.png")


def _folder_bytes(out, name="table"):
    return {f: (out / name / f).read_bytes() for f in RESULT_FILES}


def _in_memory_bytes(result) -> int:
    """Bytes of the numpy arrays a result holds in memory (its ColumnFiles hold none)."""
    return sum(v.nbytes for v in result.values() if isinstance(v, np.ndarray))


def test_a_streamed_run_writes_the_in_memory_runs_bytes_serial_and_parallel(monkeypatch, tmp_path):
    from dexter_drake.app.trial_store import FOLDER

    reference = _run(tmp_path, "memory", 40, trials=3)  # 40 <= CHUNK_ROWS: in memory, as before
    monkeypatch.setattr(step_columns, "CHUNK_ROWS", 16)  # 40 actions: two full chunks and a part
    for jobs in (1, 2):
        p = prepare("table", resolve_scenario("table"), "table", 0, 40)
        out = tmp_path / f"streamed-{jobs}"
        assert reproduce.execute(p, "sampled", 3, jobs, out, show_progress=False) == reference
        assert _folder_bytes(out) == _folder_bytes(tmp_path / "memory"), jobs
        assert verify_run(out / "table") == []
        entries = sorted((out / FOLDER).iterdir())
        assert len(entries) == 3 and not [e for e in entries if e.name.startswith(".")]  # no scratch left
        with zipfile.ZipFile(entries[0]) as z:  # the long columns stored, the rest compressed
            kinds = {i.filename[:-4]: i.compress_type for i in z.infolist()}
        assert {k for k, c in kinds.items() if c == zipfile.ZIP_STORED} == set(step_columns.COLUMNS)


def test_a_streamed_trials_result_is_read_from_its_entry_and_does_not_grow(monkeypatch, tmp_path):
    from dexter_drake.app.runner import Runner, RunnerOptions
    from dexter_drake.app.trial_store import TrialStore
    from dexter_drake.app.trial_task import Task

    monkeypatch.setattr(step_columns, "CHUNK_ROWS", 16)
    held, whole = {}, {}
    for actions in (40, 200):
        p = prepare("table", resolve_scenario("table"), "table", 0, actions)
        task = Task("sampled", p.spec, 1)
        with Runner(RunnerOptions(quiet=True), tmp_path / f"out{actions}") as runner:
            (result,) = runner.run([task])
        entry = TrialStore.under(tmp_path / f"out{actions}").path(task.key())
        for name in step_columns.COLUMNS:
            column = result[name]
            assert isinstance(column, step_columns.ColumnFile) and column.path == str(entry)
            assert len(column) == actions and column.offset > 0
        with np.load(entry) as z:  # numpy reads the entry; the columns read in place say the same
            for name in step_columns.COLUMNS:
                assert np.array_equal(z[name], np.asarray(result[name]))
                assert np.array_equal(z[name][10:35], result[name][10:35])
        held[actions] = _in_memory_bytes(result)
        whole[actions] = sum(np.asarray(result[k]).nbytes for k in step_columns.COLUMNS)
    assert held[40] == held[200] < 200  # what the result holds in memory does not grow with the actions
    assert whole[200] == 5 * whole[40]  # (the columns themselves do)


def test_a_stored_column_torn_or_flipped_is_no_entry_and_is_recomputed(monkeypatch, tmp_path):
    from dexter_drake.app.runner import Runner, RunnerOptions
    from dexter_drake.app.trial_store import TrialStore
    from dexter_drake.app.trial_task import Task

    monkeypatch.setattr(step_columns, "CHUNK_ROWS", 16)
    p = prepare("table", resolve_scenario("table"), "table", 0, 40)
    reference = _run(tmp_path, "whole", 40, trials=3)
    out = tmp_path / "damaged"
    _run(tmp_path, "damaged", 40, trials=3)
    store = TrialStore.under(out)
    keys = [Task("sampled", p.spec, t).key() for t in range(3)]
    flipped = bytearray(store.path(keys[0]).read_bytes())
    offset = next(iter(npz_stream.stored_members(store.path(keys[0])).values()))[0]
    flipped[offset + 3] ^= 0xFF  # one byte of a stored column: the zip is whole, its CRC is not
    store.path(keys[0]).write_bytes(bytes(flipped))
    torn = store.path(keys[1])
    torn.write_bytes(torn.read_bytes()[: torn.stat().st_size // 2])
    assert store.get(keys[0]) is None and store.get(keys[1]) is None and store.get(keys[2]) is not None
    with Runner(RunnerOptions(quiet=True), out) as runner:
        summary = reproduce.run_prepared([p], "sampled", 3, runner, out)["table"]
    assert (runner.stats[0].stored, runner.stats[0].computed) == (1, 2)
    assert summary == reference and _folder_bytes(out) == _folder_bytes(tmp_path / "whole")


def test_a_killed_workers_streamed_columns_are_removed_when_the_store_opens(tmp_path):
    import subprocess
    import sys

    from dexter_drake.app.trial_store import TrialStore
    from dexter_drake.app.trial_task import Task, columns_folder

    p = prepare("table", resolve_scenario("table"), "table", 0, 40)
    folder = tmp_path / "trial_store"
    mine = columns_folder(Task("sampled", p.spec, 0, scratch=str(folder), chunk_rows=16))
    assert mine is not None and columns_folder(Task("sampled", p.spec, 0, scratch=str(folder))) is None
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    theirs = folder / f".columns-trial0.partial-{dead.pid}-0a1b2c3d"
    for path in (theirs, mine):
        step_columns.StepColumns(40, 2, path, chunk_rows=16).append(next(_records(1)))
    assert TrialStore(folder).removed_leftovers == 1
    assert not theirs.exists() and (tmp_path / "trial_store" / mine.split("/")[-1] / "action.bin").exists()


def test_without_an_output_folder_a_long_trial_streams_into_a_store_removed_at_close(monkeypatch):
    from dexter_drake.app.runner import Runner, RunnerOptions
    from dexter_drake.app.trial_task import Task
    from dexter_drake.exploration_loop import run_trial_plain

    s = prepare("table", resolve_scenario("table"), "table", 0, 40).spec
    memory = run_trial_plain(s.scenario, s.calibration, s.config, s.model_config, s.seed, 2, 40)
    monkeypatch.setattr(step_columns, "CHUNK_ROWS", 16)
    with Runner(RunnerOptions(quiet=True)) as runner:
        (result,) = runner.run([Task("plain", s, 2)])
        folder = runner._temporary.folder
        assert [p.suffix for p in folder.iterdir()] == [".npz"]  # the entry; the trial's scratch is gone
        assert isinstance(result["reward"], step_columns.ColumnFile)
        for name, values in memory.items():
            assert np.array_equal(np.asarray(result[name]), values), name
    assert not folder.exists()


def test_dask_streamed_run_gives_the_serial_in_memory_bytes(monkeypatch, tmp_path):
    pytest.importorskip("distributed", reason="the optional extra [cluster] (dask distributed) is not installed")
    from dexter_drake.app.runner import Runner, RunnerOptions

    reference = _run(tmp_path, "memory", 40, trials=2)
    monkeypatch.setattr(step_columns, "CHUNK_ROWS", 16)
    p = prepare("table", resolve_scenario("table"), "table", 0, 40)
    with Runner(RunnerOptions(executor="dask", jobs=2, quiet=True), tmp_path / "dask") as runner:
        assert reproduce.run_prepared([p], "sampled", 2, runner, tmp_path / "dask")["table"] == reference
    assert _folder_bytes(tmp_path / "dask") == _folder_bytes(tmp_path / "memory")


def test_sigkill_while_a_trial_streams_leaves_nothing_the_rerun_does_not_clean(tmp_path):
    """A real SIGKILL of `reproduce` while a trial's columns are streaming; the rerun removes
    them, finishes the rest and writes the bytes of an unbroken run."""
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from dexter_drake.app.trial_store import FOLDER

    root = Path(__file__).resolve().parents[1]
    code = ("import sys; from dexter_drake import step_columns; step_columns.CHUNK_ROWS = 16; "
            "from dexter_drake.app import cli; sys.exit(cli.main(sys.argv[1:]))")
    argv = [sys.executable, "-c", code, "reproduce", "--experiment", "table", "--trials", "8", "--actions", "60",
            "--seed", "5", "--quiet"]
    out, whole = tmp_path / "killed", tmp_path / "whole"
    proc = subprocess.Popen(argv + ["--out", str(out)], cwd=root)
    deadline, caught = time.monotonic() + 120, False
    while time.monotonic() < deadline and proc.poll() is None and not caught:
        store = out / FOLDER
        caught = store.is_dir() and any(p.name.startswith(".columns-") and (p / "action.bin").exists()
                                        for p in store.iterdir())
        time.sleep(0.002)
    assert caught and proc.poll() is None, "no trial was caught streaming"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert [p for p in (out / FOLDER).iterdir() if p.name.startswith(".columns-")]  # the killed trial's
    done = subprocess.run(argv + ["--out", str(out)], cwd=root, capture_output=True)
    assert done.returncode == 0, done.stderr.decode()
    assert not [p for p in (out / FOLDER).iterdir() if p.name.startswith(".")]
    assert len(list((out / FOLDER).iterdir())) == 8
    p = prepare("table", resolve_scenario("table"), "table", 5, 60)  # unbroken, in memory
    reproduce.execute(p, "sampled", 8, 1, whole, show_progress=False)
    assert _folder_bytes(out) == _folder_bytes(whole) and verify_run(out / "table") == []
