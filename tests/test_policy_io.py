"""Policy files: round trip, and a clear error for corrupt or mismatched files."""

import json

import pytest

from dexter_drake.errors import ConfigError
from dexter_drake.policy_io import SchemaPolicy, load_policy, policy_to_json, save_policy
from dexter_drake.schema import REACHTOUCH, SEARCHTRACK
from dexter_drake.schema_learning import LearningParams, greedy_transition_counts, learn_on_model
from schema_doubles import SearchTrackWorldDouble


@pytest.fixture(scope="module")
def learned():
    params = LearningParams(epsilon=0.25)
    res = learn_on_model(SEARCHTRACK, SearchTrackWorldDouble(), 60, seed=4, params=params)
    return SchemaPolicy(SEARCHTRACK, res.learner, "green", 4, 60, "model", params, res.curve,
                        greedy_transition_counts(SEARCHTRACK, res.transitions, res.learner))


def test_round_trip(tmp_path, learned):
    path = tmp_path / "st.json"
    save_policy(path, learned)
    dut = load_policy(path, expect_schema="searchtrack")
    assert dut.spec is SEARCHTRACK and dut.colour == "green" and dut.seed == 4 and dut.mode == "model"
    assert dut.learner.q.to_json() == learned.learner.q.to_json()
    assert {k: list(v) for k, v in dut.learner.visits.items()} == \
        {k: list(v) for k, v in learned.learner.visits.items()}
    assert dut.greedy == learned.greedy
    assert dut.params == learned.params
    assert dut.curve == learned.curve
    data = json.loads(path.read_text())
    assert data["versions"]["drake"] == "1.51.1"
    assert data["matches_fig2"] == learned.matches_fig2
    # Byte-stable: saving the loaded policy gives the same file.
    again = tmp_path / "again.json"
    save_policy(again, dut)
    assert again.read_text() == path.read_text()


def _corrupt(tmp_path, learned, change):
    data = policy_to_json(learned)
    change(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("change, field", [
    (lambda d: d.update(format="something-else"), "format"),
    (lambda d: d.update(format_version=99), "format_version"),
    (lambda d: d.update(schema="GRASP"), "schema"),
    (lambda d: d.update(actions=list(REACHTOUCH.action_names)), "actions"),
    (lambda d: d.update(components=["track", "saccade"]), "components"),
    (lambda d: d["q"].update({"XX": [0.0, 1.0]}), "q.XX"),
    (lambda d: d["q"].update({"XY": [0.0, 1.0, 2.0]}), "q.XY"),
    (lambda d: d["q"].update({"XX": [0.0, "one", 2.0]}), "q.XX"),
    (lambda d: d["greedy"].update({"XX": "track" if d["greedy"]["XX"] != "track" else "saccade"}),
     "greedy.XX"),
    (lambda d: d["learning"].update(discount=1.5), "learning.discount"),
    (lambda d: d["learning"].update(gamma=0.9), "learning.gamma"),
    (lambda d: d.update(colour="mauve"), "colour"),
    (lambda d: d.update(mode="dreamt"), "mode"),
    (lambda d: d.pop("seed"), "seed"),
], ids=lambda x: x if isinstance(x, str) else "")
def test_corrupt_file_names_file_and_field(tmp_path, learned, change, field):
    path = _corrupt(tmp_path, learned, change)
    with pytest.raises(ConfigError) as info:
        load_policy(path)
    assert info.value.file == str(path)
    assert info.value.field == field


def test_nan_and_broken_json_and_missing_file(tmp_path, learned):
    text = json.dumps(policy_to_json(learned)).replace('"seed": 4', '"seed": NaN', 1)
    nan = tmp_path / "nan.json"
    nan.write_text(text)
    with pytest.raises(ConfigError, match="seed"):
        load_policy(nan)
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": ')
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_policy(broken)
    with pytest.raises(ConfigError, match="cannot read"):
        load_policy(tmp_path / "missing.json")


def test_mismatched_schema_is_refused(tmp_path, learned):
    path = tmp_path / "st.json"
    save_policy(path, learned)
    with pytest.raises(ConfigError, match="SEARCHTRACK policy") as info:
        load_policy(path, expect_schema="REACHTOUCH")
    assert info.value.field == "schema"


def test_cli_error_is_one_line_exit_2(tmp_path, learned, capsys):
    from dexter_drake.app.cli import main

    path = _corrupt(tmp_path, learned, lambda d: d.update(actions=["a", "b", "c"]))
    code = main(["run-schema", "SEARCHTRACK(green)", "--policy", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "actions" in err and str(path) in err
