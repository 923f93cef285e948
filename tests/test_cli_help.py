"""What a new user is told: help texts, --version, unknown names and options, report's target."""

import subprocess
import sys
from importlib import metadata

import pytest

from dexter_drake.app import cli
from dexter_drake.scenario import SHIPPED


def _help(*command: str) -> None:
    with pytest.raises(SystemExit) as done:
        cli.build_parser().parse_args([*command, "--help"])
    assert done.value.code == 0


def test_version_names_package_drake_and_python(capsys):
    with pytest.raises(SystemExit) as done:
        cli.main(["--version"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert f"dexter-drake {metadata.version('dexter-drake')}" in out
    assert f"drake {metadata.version('drake')}" in out
    assert f"Python {sys.version_info.major}.{sys.version_info.minor}" in out


def test_graph_help_lists_every_registered_target(capsys):
    from dexter_drake.app.cli_station import GRAPH_TARGETS

    _help("graph")
    out = " ".join(capsys.readouterr().out.split())
    assert {"station", "exploration", "schema reachtouch", "schema searchtrack"} <= set(GRAPH_TARGETS)
    for target in GRAPH_TARGETS:
        assert target in out, target


def test_reproduce_help_gives_defaults_of_experiment_and_mode(capsys):
    _help("reproduce")
    out = " ".join(capsys.readouterr().out.split())
    assert "(default: all)" in out and "(default: sampled)" in out
    assert "make demo" in out  # which mode the demo runs, since it differs


def test_learn_schema_help_is_its_own_usage_only(capsys):
    _help("learn-schema")
    out = capsys.readouterr().out
    assert out.count("usage:") == 1 and "run-schema" not in out
    assert "recorded" in out and "robot" in out


def test_misspelt_option_prints_the_subcommands_usage(capsys):
    assert cli.main(["reproduce", "--tirals", "3"]) == 2  # one line (the error boundary, issue 19)
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "usage: dexter-drake reproduce" in err
    assert "unrecognized arguments: --tirals 3" in err


@pytest.mark.parametrize("command", [["explore", "--trials", "1", "--actions", "2", "--scenario"],
                                     ["graph", "station", "--out", "x.dot", "--scenario"]])
def test_unknown_scenario_name_lists_the_shipped_names(capsys, command, tmp_path):
    assert cli.main([*command, "three_objects"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "three_objects" in err
    for name in SHIPPED:
        assert name in err


def test_explore_takes_a_shipped_name(capsys):
    assert cli.main(["explore", "--scenario", "table", "--trials", "1", "--actions", "3", "--quiet"]) == 0
    assert "table" in capsys.readouterr().out


def _git(cwd, *args):
    subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True)


def _result_folder(root):
    """A small `reproduce --out` folder (the table experiment, 2 trials x 5 actions)."""
    from dexter_drake.app.reproduce import reproduce

    reproduce(["table"], trials=2, actions=5, show_progress=False, out=root)
    assert (root / "table" / "summary.json").is_file()


def test_report_writes_into_the_result_folder_by_default(tmp_path, capsys):
    _result_folder(tmp_path / "run")
    assert cli.main(["report", "--sampled", str(tmp_path / "run")]) == 0
    assert (tmp_path / "run" / "results.md").read_text().startswith("# Results")
    assert not (tmp_path / "docs").exists()


def test_report_never_overwrites_a_tracked_file_without_force(tmp_path, capsys):
    repo = tmp_path / "repo"
    (repo / "docs").mkdir(parents=True)
    committed = repo / "docs" / "results.md"
    committed.write_text("committed results\n")
    _git(repo, "init", "-q")
    _git(repo, "add", "docs/results.md")
    _result_folder(tmp_path / "run")
    assert cli.main(["report", "--sampled", str(tmp_path / "run"), "--out", str(committed)]) == 2
    err = capsys.readouterr().err
    assert "--force" in err and str(committed) in err
    assert committed.read_text() == "committed results\n"
    assert cli.main(["report", "--sampled", str(tmp_path / "run"), "--out", str(committed), "--force"]) == 0
    assert committed.read_text().startswith("# Results")
