"""Closing the loop on the simulated robot: director physics, perception-only features,
a short physics trial, parallel trials equal to serial ones."""

from __future__ import annotations

import dataclasses

import json

import numpy as np
import pytest

from dexter_drake.app.run_config import explorer_config, prepare
from dexter_drake.sampled_world import paper_calibration
from dexter_drake.scenario import resolve_scenario, shipped_scenario_path

pytestmark = pytest.mark.physics

THREE = resolve_scenario("three-objects")


def _built(scenario=THREE, seed=0, trial=0):
    from dexter_drake.diagrams.exploration import build_exploration

    config, model_config = explorer_config(scenario)
    return build_exploration(scenario, paper_calibration(), config, model_config, seed, trial)


def _first_context(built, step=0, moves=None):
    """Applies the director's scene of `step` (then `moves`: {ball: offset, m}), simulates
    until the world has settled, and returns (outcome before action 0, placements, truth)."""
    from pydrake.systems.analysis import Simulator

    from dexter_drake.robot_world import Phase

    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    placements = {p.name: np.asarray(p.position) for p in built.director.apply(context, step)}
    for name, offset in (moves or {}).items():
        placements[name] = placements[name] + offset
        built.station.set_object_position(context, name, placements[name])
    simulator.Initialize()
    world_context = built.world.GetMyContextFromRoot(context)
    while built.world.world_state(world_context).phase in (Phase.SCENE, Phase.SETTLE):
        simulator.AdvanceTo(context.get_time() + 0.04)
        assert context.get_time() < 3.0
    truth = np.asarray(built.diagram.GetOutputPort("object_poses").Eval(context)).reshape(-1, 7)
    return built.world.world_state(world_context).outcome, placements, truth


def test_director_places_balls_at_rest_on_the_table():
    """Placed balls touch the table top (no interpenetration) and stay put (no rolling)."""
    from pydrake.systems.analysis import Simulator

    from dexter_drake.diagrams.station import make_station
    from dexter_drake.director import rest_posture, table_top
    from dexter_drake.dexter_model import object_position
    from dexter_drake.systems.scenario_director import ScenarioDirector

    station = make_station(THREE, cameras=False)
    top = table_top(THREE)
    for trial in range(3):
        dut = ScenarioDirector(THREE, seed=5, trial=trial, rest=rest_posture(station.info.resources, None))
        dut.bind(station, {})
        simulator = Simulator(station.diagram)
        context = simulator.get_mutable_context()
        station.hold(context)
        director_context = dut.CreateDefaultContext()
        placements = dut.placements(trial)
        for p in placements:
            station.set_object_position(context, p.name, p.position)
        simulator.Initialize()
        simulator.AdvanceTo(0.5)
        plant_context = station.plant.GetMyContextFromRoot(context)
        for p in placements:
            now = object_position(station.plant, plant_context, p.name)
            assert now[2] > top.height + 0.04 - 1e-3, (p.name, now)  # not sunk into the top
            assert np.linalg.norm(now - np.asarray(p.position)) < 2e-3, (p.name, now, p.position)
            body = station.plant.GetBodyByName(p.name)
            v = body.EvalSpatialVelocityInWorld(plant_context).translational()
            assert np.linalg.norm(v) < 5e-3
        assert dut.applied(director_context) == -1


def test_features_come_from_perception_not_ground_truth(monkeypatch):
    """Bias the station's ground-truth poses by 15 cm: the world's features do not follow
    (they come from the rendered images); moving the real ball does move them."""
    from dexter_drake.systems import ground_truth

    bias = np.array([0.15, -0.15, 0.0])
    original = ground_truth.ObjectPoses._calc_object_poses

    def biased(self, context, output):
        original(self, context, output)
        v = np.asarray(output.get_value()).reshape(-1, 7).copy()
        v[:, :3] += bias
        output.SetFromVector(v.reshape(-1))

    monkeypatch.setattr(ground_truth.ObjectPoses, "_calc_object_poses", biased)
    built = _built()
    names = built.station.info.object_names
    red = names.index("red_ball")
    i = built.behaviours.names.index("REACHTOUCH(red)")
    outcome, placed, truth = _first_context(built)
    np.testing.assert_allclose(truth[red, :3], placed["red_ball"] + bias, atol=2e-3)  # the bias is in
    assert outcome.request_id == -1 and outcome.defined[i]
    seen = outcome.context[i, :3]
    assert np.linalg.norm(seen - placed["red_ball"]) < 0.03
    assert np.linalg.norm(seen - truth[red, :3]) > 0.15

    # Move the real ball 10 cm: the perceived context follows the physics.
    moved, placed2, _ = _first_context(_built(), moves={"red_ball": np.array([0.0, -0.10, 0.0])})
    assert moved.defined[i]
    np.testing.assert_allclose(moved.context[i, :3], placed2["red_ball"], atol=0.03)
    assert moved.context[i, 1] - seen[1] == pytest.approx(-0.10, abs=0.02)


def test_short_physics_trial_three_objects():
    """10 actions of three-objects on the simulated robot, features from perception."""
    from dexter_drake.diagrams.exploration import run_physics_trial

    config, model_config = explorer_config(THREE)
    dut = run_physics_trial(THREE, paper_calibration(), config, model_config, seed=0, trial=0, actions=10)
    r = dut.result
    assert r.action.shape == (10,) and np.all((0 <= r.action) & (r.action <= 3))
    assert np.all(np.isfinite(r.reward)) and np.all(np.isfinite(r.change))
    assert [o.request_id for o in dut.outcomes] == list(range(10))
    assert [o.action for o in dut.outcomes] == list(r.action)
    assert r.executions.sum() == 10
    for o in dut.outcomes:
        if o.action == 3:  # NOOP measures nothing and earns nothing
            assert o.features == () and not o.success
        elif o.features:
            f = np.asarray(o.features)
            assert f.shape == (7,) and np.all(np.isfinite(f))
            assert 0.2 < f[0] < 1.0 and -0.6 < f[1] < 0.6 and 0.7 < f[2] < 0.9  # on the table
        assert len(o.defined) == 3 and np.isnan(o.context).sum() + np.isfinite(o.context).sum() == o.context.size
    # Every action took simulated time; a behaviour at least one settle.
    assert all(d > 0.0 for d in dut.action_sim_s)
    assert dut.sim_s > 10 * 0.5


def test_every_context_is_perceived_at_rest_even_after_the_head_moved():
    """After each action the director puts the robot back at rest (the head jumps back
    from where SEARCHTRACK left it); the settle's gap restarts perception's velocity
    filters, so the context read then measures the scene at rest: no velocity across the
    jump (with a 0.5 s settle and no gap, the context after SEARCHTRACK(green) here read
    u-dot = -8 px/s and x-dot = 8 mm/s)."""
    from dexter_drake.diagrams.exploration import run_physics_trial

    table = resolve_scenario("table")
    config, model_config = explorer_config(table)
    dut = run_physics_trial(table, paper_calibration(), config, model_config, seed=0, trial=0, actions=4)
    st, rt = config.actions.index("SEARCHTRACK(green)"), config.actions.index("REACHTOUCH(green)")
    assert st in [o.action for o in dut.outcomes[:-1]]  # a SEARCHTRACK moved the head before a context
    for o in dut.outcomes:
        assert o.defined[st] and o.defined[rt]
        assert np.all(np.abs(o.context[st, 2:4]) < 0.5)  # u-dot, v-dot, px/s
        assert np.all(np.abs(o.context[rt, 3:6]) < 1e-3)  # x-dot, m/s


def test_parallel_physics_trials_equal_serial():
    """--jobs 2 gives the same physics results as --jobs 1 (2 trials of 1 action)."""
    from dexter_drake.app.runner import Runner, RunnerOptions
    from dexter_drake.app.trial_task import Task

    prepared = prepare("three-objects", THREE, str(shipped_scenario_path("three-objects")), 3, 1)
    tasks = [Task("physics", prepared.spec, t) for t in (0, 1)]
    with Runner(RunnerOptions(jobs=1, quiet=True)) as runner:
        serial = runner.run(tasks)
    with Runner(RunnerOptions(jobs=2, quiet=True)) as runner:
        parallel = runner.run(tasks)
    for a, b in zip(serial, parallel):
        for key in ("action", "success", "reward", "change", "predicates", "executions"):
            np.testing.assert_array_equal(a[key], b[key])
        assert a["physics"]["outcomes"] == b["physics"]["outcomes"]
        assert a["physics"]["action_sim_s"] == b["physics"]["action_sim_s"]
    assert serial[0]["physics"]["outcomes"] != serial[1]["physics"]["outcomes"]


def test_paper_mode_runs_several_experiments_robot_trials_in_one_pool(tmp_path):
    """`reproduce --mode paper --jobs 2` over two experiments runs their robot trials
    side by side and gives what `--jobs 1` gives, file for file."""
    from dexter_drake.app.reproduce import reproduce

    # Seed 2: each experiment's robot trial starts with a REACHTOUCH(red) that touches (about
    # 5 s simulated; seed 5's first actions, a blue ball out of view and one not yet there,
    # ran 13 and 21 s).
    kwargs = dict(mode="paper", trials=2, actions=1, seed=2, show_progress=False)
    serial = reproduce(["three-objects", "novel-surprise"], jobs=1, out=tmp_path / "serial", **kwargs)
    parallel = reproduce(["three-objects", "novel-surprise"], jobs=2, out=tmp_path / "parallel", **kwargs)
    assert set(parallel) == {"three-objects", "novel-surprise"}
    for name in parallel:
        a, b = serial[name], parallel[name]
        assert a["physics"]["trials"] == b["physics"]["trials"] == [0]
        assert a["fitted_calibration"] == b["fitted_calibration"]
        sa, sb = (np.load(tmp_path / run / name / "trials.npz") for run in ("serial", "parallel"))
        assert sorted(sa.files) == sorted(sb.files)
        for key in sa.files:
            np.testing.assert_array_equal(sa[key], sb[key])
        ja, jb = (json.loads((tmp_path / run / name / "physics_outcomes.json").read_text())
                  for run in ("serial", "parallel"))
        for trial in ja + jb:
            trial.pop("wall_s")  # the one thing that may differ
        assert ja == jb
        assert (tmp_path / "serial" / name / "calibration_fitted.yaml").read_text() == \
            (tmp_path / "parallel" / name / "calibration_fitted.yaml").read_text()


def test_graph_of_the_full_exploration_diagram(tmp_path):
    """`dexter-drake graph exploration` exports every part of the one Diagram."""
    from dexter_drake.app.cli import main

    out = tmp_path / "exploration.dot"
    assert main(["graph", "exploration", "--out", str(out)]) == 0
    dot = out.read_text()
    for part in ("station", "perception", "red_stereo", "blue_stereo", "sigma_selector", "SEARCHTRACK",
                 "REACHTOUCH", "robot_world", "scenario_director", "explorer", "memory_REACHTOUCH(yellow)"):
        assert part in dot, part


def test_physics_mode_cli_with_record(tmp_path):
    """`reproduce --mode physics --record`: a Meshcat replay, summary.json with the physics
    costs, and every physics outcome (1 trial of 1 action)."""
    import json

    from dexter_drake.app.cli import main

    html = tmp_path / "trial.html"
    assert main(["reproduce", "--experiment", "three-objects", "--mode", "physics", "--trials", "1",
                 "--actions", "1", "--record", str(html), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    text = html.read_text()
    assert "<html" in text[:2000].lower() and len(text) > 10000
    summary = json.loads((tmp_path / "out" / "three-objects" / "summary.json").read_text())
    assert summary["mode"] == "physics" and summary["trials"] == 1
    ph = summary["physics"]
    assert ph["wall_s_per_action"] > 0.0 and ph["real_time_factor"] > 0.0
    assert ph["sim_s_per_action"] == pytest.approx(ph["sim_s"], abs=1e-3)  # one action: its simulated time
    outcomes = json.loads((tmp_path / "out" / "three-objects" / "physics_outcomes.json").read_text())
    assert [o["request_id"] for o in outcomes[0]["outcomes"]] == [0]


def test_record_needs_a_physics_mode_and_html(tmp_path):
    from dexter_drake.app.cli import main

    assert main(["reproduce", "--experiment", "table", "--mode", "sampled", "--trials", "1", "--actions", "2",
                 "--record", str(tmp_path / "x.html"), "--quiet"]) == 2
    assert main(["reproduce", "--experiment", "table", "--mode", "physics", "--trials", "1", "--actions", "2",
                 "--record", str(tmp_path / "x.txt"), "--quiet"]) == 2
    assert not (tmp_path / "x.html").exists()
