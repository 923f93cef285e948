"""`dexter-drake claims`: seeds parsing, bad input exits 2 with one line, claims.json fields."""

import json

import pytest

from dexter_drake.app import cli
from dexter_drake.app.claims import parse_seeds
from dexter_drake.errors import ConfigError

FIELDS = ("id", "paper", "estimate", "ci_low", "ci_high", "seeds_holding", "seeds", "p_value", "verdict")


def test_seeds_parse_ranges_and_lists():
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("5,1,2-3") == [1, 2, 3, 5]
    for bad in ("", "3-1", "a", "1-"):
        with pytest.raises(ConfigError, match="seeds"):
            parse_seeds(bad)


@pytest.mark.parametrize("argv, word", [(["--seeds", "9-2"], "--seeds"), (["--trials", "0"], "--trials"),
                                        (["--set", "q_initial=lots"], "q_initial"),
                                        (["--set", "quiescence_test=t_test"], "quiescence_test"),
                                        (["--set", "noise_z=-1"], "noise_z")])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, word):
    out = tmp_path / "out"
    code = cli.main(["claims", "--experiment", "table", "--quiet", "--out", str(out), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and word in err[0]
    assert not out.exists()


def test_claims_json_has_the_issue_fields_and_the_same_bytes_with_two_jobs(tmp_path, capsys):
    outs = []
    for jobs in (1, 2):
        out = tmp_path / f"j{jobs}"
        code = cli.main(["claims", "--experiment", "novel-surprise", "--seeds", "3-5", "--trials", "4",
                         "--actions", "60", "--jobs", str(jobs), "--quiet", "--out", str(out)])
        assert code == 0
        outs.append((out / "claims.json").read_bytes())
    printed = capsys.readouterr().out
    rows = json.loads(outs[0])
    assert outs[0] == outs[1]
    assert [r["id"] for r in rows] == ["novel.early_habituation", "novel.novelty", "novel.blue_habituation",
                                      "novel.surprise"]
    for r in rows:
        for f in FIELDS:
            assert f in r, f
        assert r["seeds"] == 3 and r["verdict"] in ("reproduced", "direction only", "not reproduced")
        assert r["id"] in printed
    assert rows[0]["p_value"] >= rows[0]["p_raw"]  # Holm never lowers a p-value


def test_mechanism_counts_first_events_by_cause():
    import numpy as np

    from dexter_drake.app.claims import mechanism

    # columns: model, step, executions, count, raw, relative, own_change, by_other
    t0 = {"quiescence_events": np.array([[0, 3, 2, 2, 0.1, 0.5, 0.9, 1], [1, 9, 5, 5, 0.1, 0.01, 0.05, 0],
                                         [0, 20, 6, 6, 0.1, 0.01, 0.02, 0]])}
    t1 = {"quiescence_events": np.array([[0, 4, 4, 4, 0.1, 0.01, 0.05, 0]])}
    dut = mechanism(("A", "B", "NOOP"), {0: [t0, t1]}, 0.1)
    assert dut["A"]["events"] == 3 and dut["A"]["first_events"] == 2
    assert dut["A"]["share_by_normaliser_first"] == 0.5 and dut["A"]["share_own_convergence_first"] == 0.5
    assert dut["A"]["first_count_mean"] == 3.0 and dut["A"]["first_at_second_sample"] == 0.5
    assert dut["B"]["first_events"] == 1 and dut["B"]["share_by_normaliser_first"] == 0.0


def test_robot_modes_keep_each_seeds_folder_and_read_its_trials(tmp_path, monkeypatch):
    """Paper and physics modes run `reproduce` per seed (here its sampled path stands in for the
    robot, which takes minutes) and judge the claims on the trials it wrote."""
    import numpy as np

    from dexter_drake.app import claims as dut

    real = dut.reproduce_mod.execute
    modes = []

    def stand_in(prepared, mode, trials, jobs, out, show_progress=True, record=None, runner=None):
        modes.append((mode, prepared.spec.seed))
        return real(prepared, "sampled", trials, jobs, out, False, runner=runner)

    monkeypatch.setattr(dut.reproduce_mod, "execute", stand_in)
    result = dut.run_claims(["novel-surprise"], [2, 3], "paper", 3, 60, out=tmp_path, show_progress=False)
    assert modes == [("paper", 2), ("paper", 3)]
    for s in (2, 3):
        stored = np.load(tmp_path / f"paper-seed{s}" / "novel-surprise" / "trials.npz")
        assert stored["action"].shape == (3, 60)
    rows = json.loads((tmp_path / "claims.json").read_text())
    assert {r["mode"] for r in rows} == {"paper"} and all(r["seeds"] == 2 for r in rows)
    assert rows == json.loads(json.dumps(dut._finite(result["claims"])))


def test_claims_trials_are_runner_tasks_kept_in_the_trial_store(tmp_path, monkeypatch):
    """The sampled claims run submits plain-loop trials to the sweeps runner: with --out they land in
    its trial store, and a rerun takes every trial from there (none recomputed) with the same claims."""
    from dexter_drake.app import claims as dut
    from dexter_drake.app import runner
    from dexter_drake.app.trial_store import FOLDER

    first = dut.run_claims(["table"], [0, 1], "sampled", 3, 30, out=tmp_path, show_progress=False)
    assert len(list((tmp_path / FOLDER).glob("*.npz"))) == 2 * 3
    ran = []
    real = runner.run_task
    monkeypatch.setattr(runner, "run_task", lambda *a, **k: ran.append(a) or real(*a, **k))
    again = dut.run_claims(["table"], [0, 1], "sampled", 3, 30, out=tmp_path, show_progress=False)
    assert ran == [] and again["claims"] == first["claims"]


def test_the_ablation_runs_each_configuration_once_and_picks_by_the_declared_score(monkeypatch):
    """Every reading is its own configuration (named in full, whatever the shipped defaults); a
    candidate equal to one already run is not run again; the best score wins, ties the earlier."""
    from dexter_drake.app import claims as claims_mod

    calls = []

    def fake(experiments, seeds, mode, trials, actions, jobs, out, overrides, show_progress=True):
        calls.append(dict(overrides))
        wins = {"scale_free": 2, "sampling_noise": 2}.get(next(
            (n for n, o in claims_mod.READINGS.items() if o == dict(overrides)), ""), 1)
        rows = [{"verdict": "reproduced" if i < wins else "not reproduced", "seeds_holding": 3} for i in range(3)]
        return {"claims": rows, "mechanism": {}}

    monkeypatch.setattr(claims_mod, "run_claims", fake)
    effective = {claims_mod._effective(o) for o in claims_mod.READINGS.values()}
    assert len(effective) == len(claims_mod.READINGS)
    same = {"normalisation": "none", "quiescence_test": "threshold", "magnitude": "log_trace"}
    result = claims_mod.ablation({**claims_mod.READINGS, "same": same}, [1000])
    assert len(calls) == len(claims_mod.READINGS)  # "same" is scale_free spelt out: not run again
    assert result["best"] == "scale_free"  # ties sampling_noise, declared earlier
    assert result["rows"]["same"]["score"] == result["rows"]["scale_free"]["score"] == [2, 9]


def test_claims_json_keeps_small_p_values_and_six_significant_digits():
    from dexter_drake.app.claims import _finite

    assert _finite({"p_value": 2.7e-07, "estimate": 21.73456789, "ci": [float("nan"), 1e-12]}) == \
        {"p_value": 2.7e-07, "estimate": 21.7346, "ci": [None, 1e-12]}
