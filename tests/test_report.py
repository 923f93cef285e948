"""`dexter-drake report`: docs/results.md from result folders."""

from __future__ import annotations

import json

import pytest

from dexter_drake.errors import ConfigError
from dexter_drake.app.report import load_summaries, write_report


def _summary(mode: str, order, counts, physics=None):
    names = ["REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(blue)", "NOOP"]
    s = {"experiment": "three-objects", "mode": mode, "trials": 5, "actions": 100, "seed": 0,
         "action_names": names, "habituation_step": 31,
         "actions_before_quiescence": dict(zip(names[:3], counts)),
         "selection_rate": {n: [0.25] * 100 for n in names},
         "headline": {"habituation_step": 31, "order_by_count": order}}
    if physics:
        s["physics"] = physics
    return s


def _folder(tmp_path, mode, summary, figure=True):
    folder = tmp_path / mode / "three-objects"
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps(summary))
    if figure:
        (folder / "fig_reward.png").write_bytes(b"\x89PNG fake")
    return tmp_path / mode


def test_report_sets_modes_beside_the_paper(tmp_path):
    order = ["REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(blue)"]
    physics = {"trials": [0], "wall_s_per_action": 12.5, "real_time_factor": 0.3, "policy_source": ["shipped"],
               "behaviours": {"REACHTOUCH(red)": {"executions": 9, "mmi_success_rate": 0.75,
                                                  "features_defined_rate": 1.0}}}
    folders = {"sampled": _folder(tmp_path, "sampled", _summary("sampled", order, [6.5, 19.0, 26.0])),
               "physics": _folder(tmp_path, "physics", _summary("physics", order[::-1], [3.0, 4.0, 5.0], physics))}
    out = tmp_path / "docs" / "results.md"
    dut = write_report(folders, out)
    assert out.read_text() == dut
    assert "| executions before quiescence, REACHTOUCH(blue) | 27 | 26 | 5 |" in dut
    assert "| order by executions before quiescence | red < yellow < blue | red < yellow < blue | " \
           "blue < yellow < red |" in dut
    assert "Physics shows the sampled world's ordering: **no" in dut
    assert "12.5 s wall per action, real-time factor 0.3" in dut
    assert "| REACHTOUCH(red) | 9 | 0.75 | 1 |" in dut
    assert (tmp_path / "docs" / "results" / "physics" / "three-objects" / "fig_reward.png").is_file()
    assert "](results/sampled/three-objects/fig_reward.png)" in dut


def test_report_rejects_missing_folders(tmp_path):
    with pytest.raises(ConfigError, match="no such result folder"):
        load_summaries(tmp_path / "nowhere", "--physics")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="summary.json"):
        load_summaries(tmp_path / "empty", "--paper")
    with pytest.raises(ConfigError):
        write_report({}, tmp_path / "r.md")


def test_orderings_of_each_experiment_and_their_agreement():
    from dexter_drake.app.report import orderings, orderings_agree

    table = {"action_names": ["SEARCHTRACK(green)", "REACHTOUCH(green)", "NOOP"],
             "actions_before_quiescence": {"SEARCHTRACK(green)": 3.0, "REACHTOUCH(green)": 7.5},
             "headline": {"reachtouch_overtakes_searchtrack_at_step": 4}}
    assert orderings("table", table) == {"reachtouch_overtakes_searchtrack": True}
    never = dict(table, headline={"reachtouch_overtakes_searchtrack_at_step": None})
    assert orderings_agree("table", table, never) == {"reachtouch_overtakes_searchtrack": False}
    unordered = {"headline": {"habituation_step": 31}}  # a model never quiesced: no order
    assert orderings_agree("three-objects", unordered, {"headline": {"order_by_count": ["a", "b"]}}) == {
        "order_by_count": None}
    names = ["REACHTOUCH(red)", "REACHTOUCH(blue)", "NOOP"]
    novel = {"action_names": names, "headline": {
        "novelty_selection_26_35": {"REACHTOUCH(blue)": 0.6, "REACHTOUCH(red)": 0.2},
        "surprise_red_selection": {"41_50": 0.3, "51_60": 0.8},
        "surprise_mean_reward": {"41_50": 0.01, "51_60": 0.4}}}
    flat = {"action_names": names, "headline": {
        "novelty_selection_26_35": {"REACHTOUCH(blue)": 0.3, "REACHTOUCH(red)": 0.4},
        "surprise_red_selection": {"41_50": 0.3, "51_60": 0.8}}}
    assert orderings("novel-surprise", novel) == {"novel_blue_selected_over_red": True,
                                                  "surprise_red_selected_more": True, "surprise_reward_rises": True}
    assert orderings_agree("novel-surprise", novel, flat) == {"novel_blue_selected_over_red": False,
                                                              "surprise_red_selected_more": True,
                                                              "surprise_reward_rises": None}


def test_report_shows_claims_and_rebuilds_from_the_committed_copies(tmp_path):
    claims_dir = tmp_path / "held-out"
    claims_dir.mkdir()
    row = {"id": "three.order", "paper": None, "estimate": 1.5, "ci_low": 1.1, "ci_high": 1.8,
           "seeds_holding": 19, "seeds": 20, "p_value": 1e-5, "verdict": "reproduced"}
    (claims_dir / "claims.json").write_text(json.dumps([row]))
    (claims_dir / "run.json").write_text(json.dumps({"command": "dexter-drake claims --seeds 0-19", "mode": "sampled",
                                                     "seeds": list(range(20)), "trials": 25, "actions": 100}))
    order = ["REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(blue)"]
    folders = {"sampled": _folder(tmp_path, "sampled", _summary("sampled", order, [6.5, 19.0, 26.0]))}
    out = tmp_path / "docs" / "results.md"
    first = write_report(folders, out, {"held-out": claims_dir})
    assert "| three.order | - | 1.5 [1.1, 1.8] | 19/20 | 1e-05 | reproduced |" in first
    assert "`dexter-drake claims --seeds 0-19`" in first and str(tmp_path) not in first
    assert (tmp_path / "docs" / "results" / "claims" / "held-out" / "claims.json").is_file()
    assert (tmp_path / "docs" / "results" / "sampled" / "three-objects" / "summary.json").is_file()
    again = write_report({}, out)  # from the copies beside the report alone
    assert again == first


def test_report_shows_an_ablation_with_its_command_and_best_row(tmp_path):
    folder = tmp_path / "readings"
    folder.mkdir()
    claim = {"id": "three.order", "estimate": 1.5, "ci_low": 1.0, "ci_high": 2.0, "verdict": "reproduced"}
    rows = {"shared_max": {"overrides": {}, "score": [6, 80], "claims": [claim]},
            "per_model_max": {"overrides": {"normalisation": "per_model"}, "score": [4, 60], "claims": []}}
    (folder / "ablation_readings.json").write_text(json.dumps(
        {"seeds": list(range(10)), "trials": 25, "actions": 100, "best": "shared_max", "rows": rows}))
    dut = write_report({}, tmp_path / "docs" / "results.md", {"readings": folder})
    assert "`dexter-drake claims --ablation readings --seeds 0-9 --trials 25 --actions 100`" in dut
    assert "best: **shared_max**" in dut
    assert "| shared_max | (shipped) | 6, 80 | – | – | 1.5 [1, 2] reproduced |" in dut
    assert "| per_model_max | normalisation=per_model | 4, 60 |" in dut
