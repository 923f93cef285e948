"""Physics-mode cost: wall time per action and per 100-action trial, real-time factor,
a profile split between physics, rendering, perception, control and learning, and
the speed-up of `--jobs 2` over `--jobs 1`.

Issue 14: the configurations of `bench.physics_configs.CONFIGS` run in one process,
one after the other, on one core, from the one before issue 14 (both colour cameras
sampled at 10 Hz throughout) to today's defaults, one speed-up at a time; each row
carries the previous configuration's figure as `baseline` and their `ratio`, so
each speed-up is measured alone, and the last rows compare today with the first.
The bit-identical speed-ups are always on, so in every configuration's figures:
idle controllers' predicates no longer compute phi, and the trial's monitor
asks the director only in the SCENE phase.

The profile: the Python callbacks are timed with cProfile and attributed by the
module they live in (perception, control, learning), with the numpy and other
calls they make (cumulative time of each call into the category); the rest of the run is
C++ inside the Simulator (the MultibodyPlant step and the VTK renders), split
between them by the measured cost of one colour render per camera frame times
the frames rendered (2 cameras at the scenario's rate).
"""

from __future__ import annotations

import cProfile
import os
import pickle
import pstats
import time

import numpy as np
from bench import physics_configs, pin_one_core

#: Module path fragments -> profile category (first match wins).
CATEGORIES = (
    ("perception", ("systems/perception.py", "dexter_drake/perception.py", "systems/robot_world.py",
                    "dexter_drake/robot_world.py")),
    ("control", ("systems/controllers.py", "dexter_drake/control_basis.py", "dexter_drake/potentials.py",
                 "systems/predicates.py", "dexter_drake/predicate.py", "systems/schema_policy.py",
                 "dexter_drake/schema_learning.py", "dexter_drake/schema.py", "systems/motor_units.py",
                 "systems/contact_sensing.py")),
    ("learning", ("systems/affordance_memory.py", "systems/explorer.py", "dexter_drake/exploration.py",
                  "dexter_drake/affordance.py", "dexter_drake/intrinsic_reward.py", "dexter_drake/qlearning.py",
                  "systems/scenario_director.py", "dexter_drake/director.py")),
)


def _spec(actions: int, seed: int = 0, overrides: dict | None = None, experiment: str = "three-objects"):
    """The run spec of `experiment` with a configuration's `overrides` (`physics_configs`)."""
    import dataclasses

    from dexter_drake.app.run_config import prepare
    from dexter_drake.scenario import resolve_scenario, shipped_scenario_path

    spec = prepare(experiment, resolve_scenario(experiment), str(shipped_scenario_path(experiment)), seed,
                   actions).spec
    return dataclasses.replace(spec, scenario=physics_configs.apply(spec.scenario, overrides or {}))


def _category(filename: str) -> str | None:
    for name, fragments in CATEGORIES:
        if any(filename.endswith(f) for f in fragments):
            return name
    return None


def _category_times(stats: pstats.Stats) -> dict[str, float]:
    """Seconds spent inside each category's Python functions, numpy and callees included.

    Each call entering a category from outside it (a Drake callback from the
    Simulator's C++, or a call from another module) counts with its cumulative
    time, so numpy work done for perception counts as perception, not as
    C++ physics; a call from one category into another counts in the callee's
    only; a callback entered through another callback's port `Eval` is
    already in that callback's time and is not counted again. (Own time
    alone, `tottime`, missed the numpy kernels.)
    """
    out = {name: 0.0 for name, _ in CATEGORIES}
    for (filename, _, _), (_, _, _, _, callers) in stats.stats.items():
        cat = _category(filename)
        if cat is None:
            continue
        for (caller_file, _, caller), (_, _, _, cumtime) in callers.items():
            if caller_file == "~" and not any(k in caller for k in _TOP_LEVEL):
                continue  # nested: a callback's port Eval, already inside its caller's time
            other = _category(caller_file)
            if other != cat:
                out[cat] += cumtime
                if other is not None:  # e.g. a controller projecting with the camera model
                    out[other] -= cumtime
    return out


#: The built-in calls through which the Simulator enters the Python callbacks.
_TOP_LEVEL = ("AdvanceTo", "Initialize")


def _render_ms(scenario) -> float:
    """CPU ms of one colour render of one head camera, median of 10."""
    import dataclasses

    from dexter_drake.diagrams.station import make_station
    from dexter_drake.resources import set_positions

    station = make_station(dataclasses.replace(scenario, cameras=dataclasses.replace(
        scenario.cameras, sample_depth=False)))
    context = station.diagram.CreateDefaultContext()
    station.hold(context)
    sensor = station.diagram.GetSubsystemByName("left_camera").GetSubsystemByName("rgbd_sensor")
    sensor_context = sensor.GetMyContextFromRoot(context)
    head = station.info.resources["head"]
    times = []
    for k in range(11):
        set_positions(station.plant, station.plant_context(context), head, head.home + [0.002 * k, 0.0, 0.0, 0.0])
        t0 = time.process_time()
        sensor.color_image_output_port().Eval(sensor_context)
        if k:
            times.append(time.process_time() - t0)
    return 1e3 * float(np.median(times))


def _trial(spec, actions: int, profile: bool, options: dict | None = None):
    """(trial, build wall s, cpu s of the run, stats): the diagram is built first (with the
    configuration's `build_exploration` options), outside the run's wall time (a fixed cost
    per trial, not per action)."""
    from dexter_drake.diagrams.exploration import build_exploration, run_physics_trial

    t0 = time.perf_counter()
    built = build_exploration(spec.scenario, spec.calibration, spec.config, spec.model_config, spec.seed, 0,
                              **(options or {}))
    build_s = time.perf_counter() - t0
    profiler = cProfile.Profile(time.process_time) if profile else None  # CPU time: shares stay true under load
    cpu0 = time.process_time()
    if profiler:
        profiler.enable()
    t = run_physics_trial(spec.scenario, spec.calibration, spec.config, spec.model_config, spec.seed, 0, actions,
                          built=built)
    if profiler:
        profiler.disable()
    return t, build_s, time.process_time() - cpu0, (pstats.Stats(profiler) if profiler else None)


def _measure(actions: int, overrides: dict) -> dict:
    """Wall, simulated and CPU figures and the profile's shares of one configuration."""
    spec, options = _spec(actions, overrides=overrides), physics_configs.build_options(overrides)
    render_on_demand = spec.scenario.cameras.render_on_demand
    trial, build_s, cpu_plain, _ = _trial(spec, actions, False, options)  # wall figures, no profiler
    profiled, _, cpu, stats = _trial(spec, actions, True, options)  # the same trial again, for the split
    cats = _category_times(stats)
    segmented = sum(n for (f, _, fn), (_, n, *_rest) in stats.stats.items()
                    if f.endswith("dexter_drake/perception.py") and fn == "colour_blobs")
    frames = segmented if render_on_demand else 2 * spec.scenario.cameras.rate * profiled.sim_s
    render_s = frames * _render_ms(spec.scenario) / 1e3
    if render_on_demand:  # rendered inside perception's update, so inside its cumulative time
        cats["perception"] = max(cats["perception"] - render_s, 0.0)
    physics_s = max(cpu - sum(cats.values()) - render_s, 0.0)
    return {"trial": trial, "profiled": profiled, "build_s": build_s, "cpu_per_action": cpu_plain / actions,
            "names": list(spec.config.actions),
            "frames_per_sim_s": frames / profiled.sim_s, "shares": {
                "physics (plant step and Drake framework, C++)": physics_s / cpu,
                "rendering (2 colour cameras)": render_s / cpu,
                "perception (segmentation, sigma)": cats["perception"] / cpu,
                "control (controllers, predicates, schemas)": cats["control"] / cpu,
                "learning (memories, explorer, director)": cats["learning"] / cpu}}


def _config_rows(label: str, m: dict, actions: int, before: dict | None) -> list[dict]:
    trial = m["trial"]

    def row(name, value, unit, key=None, **extra):
        r = {"name": f"{label}: {name}", "value": value, "unit": unit, **extra}
        if before is not None and key is not None:
            r["baseline"], r["ratio"] = before[key], value / before[key]
        return r

    per_action = trial.wall_s / actions
    rows = [
        row(f"wall per physics action ({actions} actions, 1 core, build excluded)", per_action, "s", "wall",
            target="<= 2.4"),
        row("CPU per physics action", m["cpu_per_action"], "s", "cpu"),
        row("simulated time per action", trial.sim_s / actions, "s", "sim"),
        row("real-time factor", trial.sim_s / trial.wall_s, "sim s / wall s"),
        row("wall per 100-action trial (build + 100 x per action)", m["build_s"] + 100 * per_action, "s",
            target="<= 240"),
        row("colour frames rendered per simulated second", m["frames_per_sim_s"], "1/s", "frames"),
    ]
    red = [c for o, c in zip(trial.outcomes, trial.run_cpu_s)
           if o.success and 0 <= o.action < len(m["names"]) and m["names"][o.action] == "REACHTOUCH(red)"]
    if red:  # issue 14's "REACHTOUCH(red) success in at most 2.5 s of wall time": the schema's run
        rows.append(row(f"REACHTOUCH(red) success: CPU of the schema's run, median of {len(red)}",
                        float(np.median(red)), "s", target="<= 2.5"))
    rows += [row(f"profile: {name}", share, "fraction of cpu") for name, share in m["shares"].items()]
    rows.append(row("MMI successes in the trial", int(trial.result.success.sum()), "of "
                    f"{int((trial.result.action < len(trial.result.executions) - 1).sum())} behaviours"))
    rows.append(row("profiled trial equals the unprofiled one (outcomes, simulated time)",
                    bool(pickle.dumps(trial.outcomes) == pickle.dumps(m["profiled"].outcomes)
                         and trial.sim_s == m["profiled"].sim_s), ""))
    return rows


def _figures(m: dict, actions: int) -> dict:
    t = m["trial"]
    return {"wall": t.wall_s / actions, "cpu": m["cpu_per_action"], "sim": t.sim_s / actions,
            "frames": m["frames_per_sim_s"]}


def run(quick: bool) -> list[dict]:
    """Measures physics-mode trials of three-objects, before and now; returns benchmark rows."""
    from dexter_drake.app.runner import Runner, RunnerOptions
    from dexter_drake.app.trial_task import Task

    def run_physics_trials(spec, trials, jobs):
        with Runner(RunnerOptions(jobs=jobs, quiet=True)) as runner:
            return runner.run([Task("physics", spec, t) for t in trials])

    actions = 3 if quick else 12
    pin_one_core()
    rows: list[dict] = []
    before = first = None
    for label, overrides in physics_configs.CONFIGS:
        m = _measure(actions, overrides)
        rows += _config_rows(label, m, actions, before)
        outcomes = [(o.action, o.success) for o in m["trial"].outcomes]
        if before is not None:
            rows.append({"name": f"{label}: same actions and outcomes as the configuration before it",
                         "unit": "", "value": outcomes == before["outcomes"]})
        before = dict(_figures(m, actions), outcomes=outcomes)
        first = first or before
    for key, name in (("cpu", "CPU per physics action"), ("sim", "simulated time per action")):
        rows.append({"name": f"today against before issue 14: {name}", "value": before[key], "unit": "s",
                     "baseline": first[key], "ratio": before[key] / first[key]})
    rows.append({"name": "diagram build per trial", "value": m["build_s"], "unit": "s"})
    rows.append({"name": "schema policies", "value": m["trial"].policy_source, "unit": ""})
    if not quick:
        try:
            os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
        except (AttributeError, OSError):  # pragma: no cover
            pass
        spec = _spec(3)
        t0 = time.perf_counter()
        run_physics_trials(spec, [0, 1], jobs=1)
        serial = time.perf_counter() - t0
        t0 = time.perf_counter()
        run_physics_trials(spec, [0, 1], jobs=2)
        parallel = time.perf_counter() - t0
        rows.append({"name": "--jobs 2 speed-up over --jobs 1 (2 trials x 3 actions)", "value": serial / parallel,
                     "unit": "ratio", "baseline": serial, "ratio": serial / parallel, "target": ">= 1.8"})
    return rows
