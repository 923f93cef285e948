"""The paper's three experiments through the Diagram runner: the summary's fields, user scenarios,
determinism across --jobs, and bad input. The paper's claims are tested over seeds in
tests/test_claims_properties.py (one seed's figures are a snapshot, not a property)."""

import json

import pytest

from dexter_drake.app import cli
from dexter_drake.app.reproduce import explore, reproduce
from dexter_drake.app.run_config import EXPERIMENTS

SEED = 0


@pytest.fixture(scope="module")
def paper_runs():
    return reproduce(EXPERIMENTS, trials=4, actions=100, seed=SEED, jobs=1, show_progress=False)


def _main(argv, capsys):
    """Runs the CLI with only this issue's command module (others may not exist yet)."""
    saved = cli.COMMAND_MODULES
    cli.COMMAND_MODULES = ("dexter_drake.app.cli_explore",)
    try:
        code = cli.main(argv)
    finally:
        cli.COMMAND_MODULES = saved
    return code, capsys.readouterr()


def test_summary_has_the_issue_fields(paper_runs):
    dut = paper_runs["three-objects"]
    for key in ("experiment", "mode", "trials", "actions", "seed", "action_names", "mean_reward",
                "mean_variance_change", "selection_rate", "actions_before_quiescence",
                "quiescence_step", "habituation_step", "paper"):
        assert key in dut, key
    assert dut["action_names"][-1] == "NOOP" and len(dut["mean_reward"]) == 100
    assert set(dut["selection_rate"]) == set(dut["action_names"])
    for step in range(100):
        assert sum(dut["selection_rate"][n][step] for n in dut["action_names"]) == pytest.approx(1.0)


FOUR = """
name: four-shuffled
objects:
  - {name: b, colour: blue, shape: ball, position: [0.45, -0.3, 0.79], size: [0.04], relocation_variance: 0.05}
  - {name: r, colour: red, shape: ball, position: [0.60, 0.3, 0.79], size: [0.04], relocation_variance: 0.25}
  - {name: y, colour: yellow, shape: ball, position: [0.50, 0.0, 0.79], size: [0.04], relocation_variance: 0.0025}
  - {name: t, colour: green, shape: ball, position: [0.70, -0.1, 0.79], size: [0.04], relocation_variance: 0.01}
behaviours: ["REACHTOUCH(blue)", "REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(green)"]
"""


def test_four_shuffled_objects_order_by_variance_not_by_file_position(tmp_path):
    path = tmp_path / "four.yaml"
    path.write_text(FOUR)
    dut = explore(str(path), trials=25, actions=100, seed=SEED, show_progress=False)
    abq = dut["actions_before_quiescence"]
    by_variance = ["REACHTOUCH(yellow)", "REACHTOUCH(green)", "REACHTOUCH(blue)", "REACHTOUCH(red)"]
    assert all(abq[n] is not None for n in by_variance)
    assert sorted(abq, key=abq.get) == by_variance


def test_same_seed_same_bytes_with_one_or_two_jobs(tmp_path, capsys):
    outs = []
    for jobs in (1, 2):
        out = tmp_path / f"j{jobs}"
        code, io = _main(["reproduce", "--experiment", "novel-surprise", "--trials", "6", "--actions", "40",
                          "--seed", "11", "--jobs", str(jobs), "--force", "--out", str(out)], capsys)
        assert code == 0
        assert "novel-surprise [" in io.err and "6/6" in io.err  # the progress bar
        outs.append((out / "novel-surprise" / "summary.json").read_bytes())
        for name in ("trials.npz", "fig_reward.png", "fig_variance_change.png", "fig_quiescence.png"):
            assert (out / "novel-surprise" / name).stat().st_size > 0
    assert outs[0] == outs[1]
    assert json.loads(outs[0])["seed"] == 11


GOOD = """name: mine
objects:
  - {name: ball, colour: red, shape: ball, position: [0.5, 0.2, 0.79], size: [0.04], relocation_variance: 0.01}
behaviours: ["REACHTOUCH(red)"]
"""


@pytest.mark.parametrize("text, field", [
    (GOOD.replace("name: ball, ", ""), "objects[0].name"),
    (GOOD.replace("0.01}", "-0.01}"), "objects[0].relocation_variance"),
    (GOOD.replace("colour: red", "colour: mauve"), "objects[0].colour"),
    (GOOD.replace("objects:", "objects: [[["), ""),
    (GOOD + "exploration: {normalisation: sideways}\n", "exploration.normalisation"),
])
def test_malformed_scenario_one_line_exit_2_nothing_overwritten(tmp_path, capsys, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    (out / "mine").mkdir(parents=True)
    keep = out / "mine" / "summary.json"
    keep.write_text("previous results")
    code, io = _main(["explore", "--scenario", str(path), "--trials", "2", "--actions", "5",
                      "--out", str(out), "--quiet"], capsys)
    assert code == 2
    lines = io.err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and field in lines[0]
    assert keep.read_text() == "previous results"
    assert sorted(p.name for p in out.rglob("*")) == ["mine", "summary.json"]


def test_unknown_mode_is_a_clear_error(capsys):
    from dexter_drake.errors import ConfigError
    from dexter_drake.app.run_config import check_mode

    with pytest.raises(ConfigError, match="mode"):
        check_mode("warp")
    code, io = _main(["reproduce", "--mode", "warp"], capsys)
    assert code == 2 and "--mode" in io.err and len(io.err.strip().splitlines()) == 1
