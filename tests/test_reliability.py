"""Issue 19's defects, one test each: the error boundary, names that are names, whole
result folders, loaders that defend themselves, models that stay finite, bounded runs.

All fast (no trial runs except where a run's bounds are the subject, a few actions)."""

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from dexter_drake import atomic_io
from dexter_drake.affordance import GaussianAffordanceModel, ModelConfig, load_memory, save_memory
from dexter_drake.app import cli
from dexter_drake.app.result_folder import check_output_folder, result_folder, verify_run, write_run
from dexter_drake.app.run_config import check_models_finite, prepare
from dexter_drake.errors import ConfigError
from dexter_drake.policy_io import load_policy, shipped_policy_path
from dexter_drake.sampled_world import load_calibration, paper_calibration_path
from dexter_drake.scenario import loads_scenario, resolve_scenario

GOOD = """name: mine
objects:
  - {name: table, colour: green, shape: table, position: [0.62, 0.0, 0.75], size: [0.70, 1.10, 0.04]}
  - {name: ball, colour: red, shape: ball, position: [0.5, 0.2, 0.79], size: [0.04], relocation_variance: 0.01}
behaviours: ["REACHTOUCH(red)"]
"""


def run_cli(argv, capsys):
    code = cli.main([str(a) for a in argv])
    io = capsys.readouterr()
    return code, io.err.strip().splitlines()


def one_error(lines, *needles):
    assert len(lines) == 1, lines
    assert lines[0].startswith("dexter-drake: error: "), lines
    assert "Traceback" not in lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])


def tree(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}


# -- 1. one error boundary -----------------------------------------------------------

def test_unexpected_exception_is_one_line_and_a_saved_traceback(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))

    def boom(args):
        raise ZeroDivisionError("planted")

    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    parser._subparsers._group_actions[0].choices["explore"].set_defaults(func=boom)
    code, lines = run_cli(["explore", "--scenario", "x.yaml"], capsys)
    assert code == 1 and len(lines) == 1
    assert "internal error: ZeroDivisionError: planted" in lines[0]
    saved = Path(lines[0].split("traceback saved to ")[1].split(";")[0])
    assert saved.parent == tmp_path and "Traceback" in saved.read_text() and "boom" in saved.read_text()


def test_argparse_errors_are_one_line_exit_2_naming_the_option(capsys):
    code, lines = run_cli(["reproduce", "--jobs", "two"], capsys)
    assert code == 2
    one_error(lines, "dexter-drake reproduce", "--jobs")
    code, lines = run_cli(["reproduce", "--bogus"], capsys)
    assert code == 2
    one_error(lines, "--bogus")


@pytest.mark.parametrize("argv, option", [
    (["--jobs", "0"], "--jobs"), (["--jobs", "-3"], "--jobs"), (["--jobs", "64"], "--jobs"),
    (["--seed", "-1"], "--seed"), (["--seed", str(2 ** 64)], "--seed"),
    (["--trials", "0"], "--trials"), (["--trials", str(10 ** 9)], "--trials"),
    (["--actions", str(10 ** 8)], "--actions"),
])
def test_options_out_of_bounds_exit_2_before_work(capsys, tmp_path, argv, option):
    out = tmp_path / "out"
    start = time.perf_counter()
    code, lines = run_cli(["reproduce", "--out", out, "--quiet", *argv], capsys)
    assert code == 2
    one_error(lines, option)
    assert not out.exists() and time.perf_counter() - start < 5.0


def test_jobs_above_the_cores_needs_force():
    import argparse

    cli.check_options(argparse.Namespace(jobs=cli.usable_cores()))
    with pytest.raises(cli.UsageError, match="--force"):
        cli.check_options(argparse.Namespace(jobs=cli.usable_cores() + 1))
    cli.check_options(argparse.Namespace(jobs=cli.usable_cores() + 1, force=True))


def test_run_steps_are_bounded(capsys, tmp_path):
    code, lines = run_cli(["reproduce", "--trials", "100000", "--actions", "1000", "--quiet"], capsys)
    assert code == 2
    one_error(lines, "--trials", "resource limit")


def test_unusable_out_is_found_before_any_work(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("mine")
    start = time.perf_counter()
    for out in (blocker, blocker / "sub"):
        code, lines = run_cli(["reproduce", "--experiment", "table", "--out", out, "--quiet"], capsys)
        assert code == 2
        one_error(lines, "--out", "not a folder")
    assert time.perf_counter() - start < 5.0 and blocker.read_text() == "mine"
    with pytest.raises(ConfigError, match="--out"):
        check_output_folder("a\0b")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_is_found_before_any_work(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    with pytest.raises(ConfigError, match="permission"):
        check_output_folder(ro / "out")


def test_os_errors_during_a_command_are_exit_2(monkeypatch, capsys):
    def full(args):
        raise OSError(28, "No space left on device", "/results/x.npz")

    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    parser._subparsers._group_actions[0].choices["reproduce"].set_defaults(func=full)
    code, lines = run_cli(["reproduce"], capsys)
    assert code == 2
    one_error(lines, "/results/x.npz", "No space left")


def test_run_trials_with_more_jobs_than_trials_does_not_recurse():
    from dexter_drake.app.runner import Runner, RunnerOptions
    from dexter_drake.app.trial_task import Task

    p = prepare("table", resolve_scenario("table"), "table.yaml", 0, 3)
    with Runner(RunnerOptions(jobs=2, quiet=True)) as runner:
        (result,) = runner.run([Task("sampled", p.spec, 0)])
    assert result["action"].shape == (3,)


# -- 2. names are names --------------------------------------------------------------

@pytest.mark.parametrize("name", ["../..", "..", ".", "/tmp/x", "a/b", "a\0b", "x" * 256, "névé", "-rf", ""])
def test_scenario_names_that_are_paths_are_refused(capsys, tmp_path, name):
    inputs, out = tmp_path / "inputs", tmp_path / "root" / "out"
    inputs.mkdir()
    out.mkdir(parents=True)
    path = inputs / "bad.yaml"
    path.write_text(GOOD.replace("name: mine", f"name: {json.dumps(name)}"), encoding="utf-8")
    before = tree(tmp_path)
    code, lines = run_cli(["explore", "--scenario", path, "--out", out, "--trials", "1", "--actions", "2",
                           "--quiet"], capsys)
    assert code == 2
    one_error(lines, str(path), "name")
    assert tree(tmp_path) == before


def test_result_folder_stays_under_out(tmp_path):
    assert result_folder(tmp_path, "table").parent == tmp_path.absolute()
    for bad in ("..", "a/../../b", "/etc"):
        with pytest.raises(ConfigError):
            result_folder(tmp_path, bad)


# -- 3. whole result folders ---------------------------------------------------------

def _dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def test_result_folder_lists_the_sha256_of_every_file_and_a_mixture_shows(tmp_path):
    folder = tmp_path / "exp"
    written = write_run(folder, {"trials.npz": b"old trials", "fig.png": b"png"}, {"seed": 1})
    assert set(written["files"]) == {"trials.npz", "fig.png"} and verify_run(folder) == []
    old_summary = (folder / "summary.json").read_bytes()
    write_run(folder, {"trials.npz": b"new trials", "fig.png": b"png"}, {"seed": 2})
    assert json.loads((folder / "summary.json").read_text())["seed"] == 2 and verify_run(folder) == []
    (folder / "summary.json").write_bytes(old_summary)  # what a torn set of writes left before
    assert verify_run(folder) == ["trials.npz: sha256 differs from summary.json's"]
    (folder / "stray.txt").write_text("x")
    assert "stray.txt: not listed in summary.json" in verify_run(folder)


def test_write_folder_without_atomic_exchange_replaces_whole(monkeypatch, tmp_path):
    monkeypatch.setattr(atomic_io, "_exchange", lambda a, b: False)
    folder = tmp_path / "exp"
    write_run(folder, {"a": b"1"}, {})
    write_run(folder, {"b": b"2"}, {})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp"]
    assert sorted(p.name for p in folder.iterdir()) == ["b", "summary.json"]


def test_leftovers_of_killed_runs_are_cleaned_and_a_half_swap_restored(tmp_path):
    dead = _dead_pid()
    write_run(tmp_path / "kept", {"a": b"1"}, {})
    (tmp_path / f".exp.partial-{dead}-0a1b2c3d").mkdir()  # a killed run's unfinished folder
    (tmp_path / "kept" / f".trials.npz.partial-{dead}-0a1b2c3d_x1y2.npz").write_bytes(b"torn")
    swapped = tmp_path / f".old.replaced-{dead}-0a1b2c3d"  # killed between the two renames
    swapped.mkdir()
    (swapped / "summary.json").write_text("{}")
    live = tmp_path / f".live.partial-{os.getpid()}-0a1b2c3d"  # this process: still writing
    live.mkdir()
    (tmp_path / "user.partial-notes").write_text("not ours")
    check_output_folder(tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted([live.name, "kept", "old", "user.partial-notes"])
    assert (tmp_path / "old" / "summary.json").exists()
    assert sorted(p.name for p in (tmp_path / "kept").iterdir()) == ["a", "summary.json"]


KILL_SCENARIO = GOOD.replace("name: mine", "name: killed")


def _explore_cmd(scenario: Path, out: Path, seed: int) -> list[str]:
    return [sys.executable, "-m", "dexter_drake.app.cli", "explore", "--scenario", str(scenario),
            "--out", str(out), "--trials", "1", "--actions", "3", "--seed", str(seed), "--quiet"]


def test_sigkill_at_random_moments_never_leaves_a_mixed_folder(tmp_path):
    """A few kills, at seeded random moments of a run's second half: afterwards the folder
    is the old run or the new one, whole, and the next start removes the leftovers."""
    scenario = tmp_path / "s.yaml"
    scenario.write_text(KILL_SCENARIO)
    out = tmp_path / "out"
    start = time.perf_counter()
    subprocess.run(_explore_cmd(scenario, out, 0), check=True, capture_output=True, timeout=300)
    full = time.perf_counter() - start
    folder = out / "killed"
    assert verify_run(folder) == []
    rng = np.random.default_rng(19)
    seeds = {0}
    for k in range(1, 3):
        proc = subprocess.Popen(_explore_cmd(scenario, out, k), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        time.sleep(full * rng.uniform(0.7, 1.05))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert verify_run(folder) == []
        seed = json.loads((folder / "summary.json").read_text())["seed"]
        assert seed in seeds | {k}
        seeds.add(seed)
        check_output_folder(out)  # what the next start does
        assert sorted(p.name for p in out.iterdir()) == ["killed", "trial_store"]  # + finished trials
        assert not [p for p in folder.iterdir() if p.name.startswith(".")]
        assert not [p for p in (out / "trial_store").iterdir() if p.name.startswith(".")]


# -- 4. loaders that defend themselves ----------------------------------------------

def _write(tmp_path, text, name="f.yaml") -> Path:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi")) + "name: *i\n"


@pytest.mark.parametrize("content, reason", [
    (b"name: caf\xe9\n", "not UTF-8"),
    ("name: " + "[" * 1000 + "]" * 1000, "nest"),
    ("name: x\nobjects: " + "[" * 40 + "]" * 40, "nested"),
    (BOMB, "expands to more than"),
    ("a: &a [*a]\nname: x\n", "contains it"),
    ("time_step: " + "9" * 400, "digits"),
    ("time_step: 1" + "0" * 19, "out of range"),
    ("cameras: {width: 10000000000000000000}", "out of range"),
])
def test_scenario_loader_defects(tmp_path, content, reason):
    path = _write(tmp_path, content)
    start = time.perf_counter()
    with pytest.raises(ConfigError, match=reason) as info:
        resolve_scenario(path)
    assert time.perf_counter() - start < 2.0
    assert info.value.file == str(path) and "\n" not in str(info.value)


def test_fifo_and_directory_and_huge_files_are_refused_at_once(tmp_path):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="not a regular file"):
        resolve_scenario(fifo)
    with pytest.raises(ConfigError, match="directory"):
        resolve_scenario(tmp_path)
    big = tmp_path / "big.yaml"
    with open(big, "wb") as f:
        f.truncate(5 * 1024 * 1024)
    with pytest.raises(ConfigError, match="limit"):
        resolve_scenario(big)


@pytest.mark.parametrize("edit, field", [
    ("objects:\n  - {name: ball, colour: red, size: [1.0e+200]}", "objects[0].size"),
    ("objects:\n  - {name: ball, colour: red, relocation_variance: 1.0e+304}", "objects[0].relocation_variance"),
    ("objects:\n  - {name: ball, colour: red, position: [1.0e+300, 0, 0]}", "objects[0].position"),
    ("objects:\n  - {name: ball, colour: red, mass: 1.0e+300}", "objects[0].mass"),
    ("cameras: {width: 100000}", "cameras.width"),
    ("exploration: {discount: .nan}", "exploration.discount"),
])
def test_scenario_numbers_are_physically_bounded(edit, field):
    with pytest.raises(ConfigError) as info:
        loads_scenario("name: x\n" + edit, "s.yaml")
    assert info.value.field.startswith(field)


CAL = paper_calibration_path().read_text()


@pytest.mark.parametrize("old, new, field", [
    ("noise: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.05]", "noise: [1.0e+300, 0.01, 0.01, 0.01, 0.01, 0.01, 0.05]",
     "reachtouch.noise"),
    ("model_scale: [2.0, 2.0, 5.0, 5.0, 200.0]", "model_scale: [1.0e-300, 2.0, 5.0, 5.0, 200.0]",
     "searchtrack.model_scale"),
    ("focal_length: 250.0", "focal_length: 1.0e+300", "camera.focal_length"),
    ("target: [0.62, 0.0, 0.75]", "target: [0.0, 0.11, 1.50]", "camera.target"),
    ("target: [0.62, 0.0, 0.75]", "target: [0.0, 0.11, 0.5]", "camera.target"),
    ("reach_radius: 1.0", "reach_radius: 1.0e+300", "reach_radius"),
    ("image_size: [320.0, 240.0]", "image_size: [1.0e+300, 240.0]", "camera.image_size"),
])
def test_calibration_noise_scales_and_camera_geometry_are_checked(tmp_path, old, new, field):
    assert old in CAL
    path = _write(tmp_path, CAL.replace(old, new), "cal.yaml")
    with pytest.raises(ConfigError) as info:
        load_calibration(path)
    assert info.value.field == field


@pytest.mark.parametrize("item, field", [
    ("epsilon=2", "exploration.epsilon"), ("discount=5", "exploration.discount"),
    ("learning_rate=nan", "exploration.learning_rate"), ("rho=-inf", "exploration.rho"),
    ("epsilon_m=nan", "exploration.epsilon_m"), ("normalisation=bogus", "exploration.normalisation"),
    ("hold=0", "exploration.hold"), ("surprise_alpha=1", "exploration.surprise_alpha"),
])
def test_set_goes_through_the_files_validation_and_names_set(capsys, item, field):
    code, lines = run_cli(["reproduce", "--experiment", "table", "--set", item, "--quiet"], capsys)
    assert code == 2
    one_error(lines, f"--set: {field}")
    assert "table.yaml" not in lines[0]


def _policy(tmp_path, edit) -> Path:
    data = json.loads(shipped_policy_path("reachtouch").read_text())
    edit(data)
    return _write(tmp_path, json.dumps(data), "p.json")


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["recorded_transitions"][0].update(action="fly"), "recorded_transitions[0]"),
    (lambda d: d["recorded_transitions"][0].update(state="9--"), "recorded_transitions[0].state"),
    (lambda d: d["recorded_transitions"][0].update(duration=-1), "recorded_transitions[0].duration"),
    (lambda d: d["recorded_transitions"][0].update(count=0), "recorded_transitions[0].count"),
    (lambda d: d["recorded_transitions"][0].pop("next_state"), "recorded_transitions[0].next_state"),
    (lambda d: d["transitions"][0].update(count="many"), "transitions[0].count"),
    (lambda d: d.update(seed=-1), "seed"),
    (lambda d: d.update(seed=10 ** 19), "seed"),
])
def test_policy_transitions_and_seed_are_checked(tmp_path, edit, field):
    with pytest.raises(ConfigError) as info:
        load_policy(_policy(tmp_path, edit))
    assert info.value.field == field


@pytest.mark.parametrize("text, reason", [
    (b'{"format": "caf\xe9"}', "not UTF-8"), ("[" * 1000 + "]" * 1000, "nested"),
    ('{"seed": ' + "1" * 5000 + "}", "digits"), (b"\x00\x01", "not valid JSON"),
])
def test_policy_and_memory_files_bounded(tmp_path, text, reason):
    path = _write(tmp_path, text, "x.json")
    for load in (load_policy, load_memory):
        with pytest.raises(ConfigError, match=reason):
            load(path)


def _memory(tmp_path, edit) -> Path:
    model = GaussianAffordanceModel(2)
    for x in ([0.0, 1.0], [1.0, 0.5], [2.0, 3.0]):
        model.update(x)
    path = tmp_path / "m.json"
    save_memory(path, {"REACHTOUCH(red)": model})
    data = json.loads(path.read_text())
    edit(data, data["models"]["REACHTOUCH(red)"])
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("edit, field", [
    (lambda d, m: m.update(scatter=[[1.0, 0.5], [0.0, 1.0]]), "scatter"),
    (lambda d, m: m.update(scatter=[[-3.89, 0.0], [0.0, -1.0]]), "scatter"),
    (lambda d, m: m.update(scatter=[[1.0, 2.0], [2.0, 1.0]]), "scatter"),
    (lambda d, m: m.update(dim=10 ** 9), "dim"),
    (lambda d, m: m["config"].update(prior_weight=-1), "config"),
    (lambda d, m: m.update(data_mean=[[1, 2]]), "data_mean"),
    (lambda d, m: m.update(change="big"), "change"),
    (lambda d, m: d.update(version=2), "version"),
    (lambda d, m: d.pop("format"), "format"),
])
def test_memory_scatter_dimensions_and_version_are_checked(tmp_path, edit, field):
    with pytest.raises(ConfigError) as info:
        load_memory(_memory(tmp_path, edit))
    assert info.value.field.split(".")[-1] == field or info.value.field == field


def test_shipped_policies_still_load():
    for name in ("searchtrack", "reachtouch"):
        assert load_policy(shipped_policy_path(name)).spec.name == name.upper()


# -- 5. models that stay finite ------------------------------------------------------

def test_affordance_model_rejects_non_finite_updates_and_says_so_once():
    model = GaussianAffordanceModel(2, ModelConfig(feature_scale=(1e-300, 1.0)))
    model.update([1.0, 1.0])
    before = (model.count, model.data_mean.copy(), model.scatter.copy(), model.magnitude)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        for _ in range(5):
            model.update([1e10, 1.0])  # scaled 1e310: inf
    assert model.rejected_updates == 5
    assert len([w for w in caught if "non-finite" in str(w.message)]) == 1
    assert model.count == before[0] and np.array_equal(model.scatter, before[2])
    assert np.isfinite(model.scatter).all() and np.isfinite(model.magnitude)
    assert GaussianAffordanceModel.from_json(model.to_json()).rejected_updates == 5


def test_a_run_whose_models_went_non_finite_fails():
    p = prepare("table", resolve_scenario("table"), "table.yaml", 0, 3)
    ok = {"rejected_updates": np.zeros(2, np.int64)}
    check_models_finite(p, [ok, ok])
    with pytest.raises(ConfigError) as info:
        check_models_finite(p, [ok, {"rejected_updates": np.array([0, 4])}])
    assert info.value.field == f"models.{p.names[1]}" and "trial 1" in info.value.reason


# -- 6. bounded runs -----------------------------------------------------------------

def test_step_columns_hold_a_trial_in_fixed_arrays():
    """A trial's record is allocated once (65 B per action for three models) and refuses
    more steps than it was made for; bench/bench_memory.py measures the whole run."""
    from dexter_drake.exploration import StepRecord
    from dexter_drake.step_columns import StepColumns

    cols = StepColumns(2, 3)
    assert sum(a.nbytes for a in (cols.action, cols.success, cols.reward, cols.change, cols.predicates)) == 2 * 65
    for k in range(2):
        cols.append(StepRecord(k, k, bool(k), 0.5 * k, np.full(3, k), (k, 0, 1), 0))
    arrays = cols.arrays()
    assert arrays["reward"].tolist() == [0.0, 0.5] and arrays["predicates"][1].tolist() == [1, 0, 1]
    with pytest.raises(IndexError):
        cols.append(StepRecord(2, 0, False, 0.0, np.zeros(3), (0, 0, 0), 0))
