"""Physics-mode cost: wall time per action and per 100-action trial, real-time factor,
a profile split between physics, rendering, perception, control and learning, and
the speed-up of `--jobs 2` over `--jobs 1`.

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
from bench import pin_one_core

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


def _spec(actions: int, seed: int = 0):
    from dexter_drake.app.run_config import prepare
    from dexter_drake.scenario import resolve_scenario, shipped_scenario_path

    return prepare("three-objects", resolve_scenario("three-objects"),
                   str(shipped_scenario_path("three-objects")), seed, actions).spec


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


def _trial(actions: int, profile: bool):
    """(trial, build wall s, cpu s of the run, stats): the diagram is built first, outside the
    run's wall time (a fixed cost per trial, not per action)."""
    from dexter_drake.diagrams.exploration import build_exploration, run_physics_trial

    spec = _spec(actions)
    t0 = time.perf_counter()
    built = build_exploration(spec.scenario, spec.calibration, spec.config, spec.model_config, spec.seed, 0)
    build_s = time.perf_counter() - t0
    profiler = cProfile.Profile() if profile else None
    cpu0 = time.process_time()
    if profiler:
        profiler.enable()
    t = run_physics_trial(spec.scenario, spec.calibration, spec.config, spec.model_config, spec.seed, 0, actions,
                          built=built)
    if profiler:
        profiler.disable()
    return t, build_s, time.process_time() - cpu0, (pstats.Stats(profiler) if profiler else None)


def run(quick: bool) -> list[dict]:
    """Measures physics-mode trials of three-objects; returns benchmark rows."""
    from dexter_drake.app.runner import Runner, RunnerOptions
    from dexter_drake.app.trial_task import Task

    def run_physics_trials(spec, trials, jobs):
        with Runner(RunnerOptions(jobs=jobs, quiet=True)) as runner:
            return runner.run([Task("physics", spec, t) for t in trials])

    actions = 3 if quick else 12
    pin_one_core()
    trial, build_s, _, _ = _trial(actions, profile=False)  # the wall figures, without the profiler's overhead
    per_action = trial.wall_s / actions
    rtf = trial.sim_s / trial.wall_s
    profiled, _, cpu, stats = _trial(actions, profile=True)  # the same trial again, for the split
    cats = _category_times(stats)
    cam = _spec(1).scenario.cameras
    frames = 2 * cam.rate * profiled.sim_s
    render_s = frames * _render_ms(_spec(1).scenario) / 1e3
    python_s = sum(cats.values())
    physics_s = max(cpu - python_s - render_s, 0.0)
    rows = [
        {"name": f"wall per physics action ({actions} actions, 1 core, build excluded)", "value": per_action,
         "unit": "s"},
        {"name": "diagram build per trial", "value": build_s, "unit": "s"},
        {"name": "wall per 100-action physics trial (build + 100 x per action)", "value": build_s + 100 * per_action,
         "unit": "s", "target": "<= 300"},
        {"name": "simulated time per action", "value": trial.sim_s / actions, "unit": "s"},
        {"name": "real-time factor", "value": rtf, "unit": "sim s / wall s"},
        {"name": "profile: physics (plant step, C++)", "value": physics_s / cpu, "unit": "fraction of cpu"},
        {"name": "profile: rendering (2 colour cameras)", "value": render_s / cpu, "unit": "fraction of cpu"},
        {"name": "profile: perception (segmentation, sigma)", "value": cats["perception"] / cpu,
         "unit": "fraction of cpu"},
        {"name": "profile: control (controllers, predicates, schemas)", "value": cats["control"] / cpu,
         "unit": "fraction of cpu"},
        {"name": "profile: learning (memories, explorer, director)", "value": cats["learning"] / cpu,
         "unit": "fraction of cpu"},
        {"name": "profiled trial equals the unprofiled one (outcomes, simulated time)",
         "value": bool(pickle.dumps(trial.outcomes) == pickle.dumps(profiled.outcomes)
                       and trial.sim_s == profiled.sim_s), "unit": ""},
        {"name": "schema policies", "value": trial.policy_source, "unit": ""},
        {"name": "MMI successes in the trial", "value": int(trial.result.success.sum()), "unit": "of "
         f"{int((trial.result.action < len(trial.result.executions) - 1).sum())} behaviours"},
    ]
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
