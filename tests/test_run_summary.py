"""The end of a run: the headline beside the paper, where the files went, the next command."""

import json
import re
import shlex

from dexter_drake.app import cli
from dexter_drake.app.run_config import PAPER
from dexter_drake.app.run_summary import headline_rows


def _reproduce(capsys, *extra):
    code = cli.main(["reproduce", "--experiment", "three-objects", "--trials", "2", "--actions", "30",
                     "--quiet", *extra])
    assert code == 0
    return capsys.readouterr().out


def test_reproduce_ends_with_paper_beside_measured_files_and_next_command(tmp_path, capsys):
    out = _reproduce(capsys, "--out", str(tmp_path))
    paper = PAPER["three-objects"]["actions_before_quiescence"]
    for name, value in paper.items():
        row = next(line for line in out.splitlines() if f"executions before quiescence, {name}" in line)
        cells = row.split()
        assert str(value) in cells, row  # the paper's value sits in the row
    listed = re.findall(r"^  (\S+)/: (.+)$", out, flags=re.M)
    assert listed and listed[0][0] == str(tmp_path / "three-objects")
    for name in listed[0][1].split(", "):
        assert (tmp_path / "three-objects" / name).is_file(), name
    assert {"summary.json", "trials.npz", "fig_reward.png"} <= set(listed[0][1].split(", "))
    # The printed next command works as printed.
    report = next(line for line in out.splitlines() if line.strip().startswith("dexter-drake report"))
    argv = shlex.split(report.split("#")[0])[1:]
    assert cli.main(argv) == 0
    assert (tmp_path / "results.md").read_text().startswith("# Results")


def test_without_out_it_says_nothing_was_written(capsys):
    out = _reproduce(capsys)
    assert "none written" in out and "--out DIR" in out and "dexter-drake report" not in out


def test_json_keeps_one_line_per_experiment(capsys):
    out = _reproduce(capsys, "--json").strip().splitlines()
    assert len(out) == 1 and json.loads(out[0])["experiment"] == "three-objects"


def test_an_undefined_metric_prints_a_dash_never_nan():
    summary = {"experiment": "three-objects", "mode": "sampled", "trials": 1, "actions": 5, "seed": 0,
               "action_names": ["REACHTOUCH(red)", "NOOP"], "habituation_step": None,
               "actions_before_quiescence": {"REACHTOUCH(red)": None},
               "actions_before_settled_quiescence": {"REACHTOUCH(red)": None},
               "mean_executions": {"REACHTOUCH(red)": 1.0, "NOOP": 4.0}, "headline": {},
               "selection_rate": {"REACHTOUCH(red)": [1.0] * 5, "NOOP": [0.0] * 5}}
    rows = dict((metric, measured) for metric, _, measured in headline_rows("three-objects", summary))
    assert rows["habituation step (mean r_aff stays < 0.05)"] == "-"
    assert rows["executions before quiescence, REACHTOUCH(red)"] == "-"
    assert not any("nan" in v.lower() for v in rows.values())
