"""Station benchmark: real-time factor with and without motor units and cameras.

Cases, each simulated from the home posture at the scenario's default time
step on one core (the process is pinned to one CPU; Mesa renders with one
thread):

    (a) the plant alone: no motor units, no cameras; the actuators get the
        constant gravity torques of the home posture (open loop, so the arms
        stay near home and the contact load matches the other cases);
    (b) with the motor units (implicit PD + reference filters + gravity
        compensation);
    (c) with the motor units and both head cameras rendering at
        scenario.cameras.rate (10 Hz), colour and depth;
    (c') as (c) with `cameras.sample_depth: false` (colour only: depth is
        then rendered only when read, and nothing reads it here).

Reported: the real-time factor of each, the cost ratios (b)/(a) and (c)/(a)
(targets <= 1.3 and <= 2), the render time per camera frame (colour + depth,
measured directly on the sensor), the build time, and the process's peak
resident memory.

Cost is CPU time of this process (all its threads) per simulated second, and
the real-time factors are simulated seconds per CPU second: on a machine
shared with other jobs, wall time also counts the time the process waited for
a core, which says nothing about the station. The wall-time factors are
reported too. The cases are interleaved and each is timed `repeats` times;
the fastest run counts.
"""

from __future__ import annotations

import os
import resource
import time

import numpy as np
from bench import pin_one_core

# Before anything loads Mesa: one rendering thread (see diagrams/station.py).
os.environ.setdefault("LP_NUM_THREADS", "1")


def _station_case(motor_units: bool, cameras: bool, sample_depth: bool = True):
    from pydrake.systems.analysis import Simulator

    from dexter_drake.diagrams.station import make_station
    from dexter_drake.scenario import resolve_scenario

    scenario = resolve_scenario("station")
    scenario.cameras.sample_depth = sample_depth
    station = make_station(scenario, motor_units=motor_units, cameras=cameras)
    context = station.diagram.CreateDefaultContext()
    if motor_units:
        station.hold(context)
    else:
        plant_context = station.plant_context(context)
        tau_g = station.plant.CalcGravityGeneralizedForces(plant_context)
        B = station.plant.MakeActuationMatrix()
        station.diagram.GetInputPort("actuation").FixValue(context, -(B.T @ tau_g))
    simulator = Simulator(station.diagram, context)
    simulator.Initialize()
    simulator.AdvanceTo(0.05)  # warm up (first render, caches)
    return station, simulator


def _cost_per_sim_second(cases, duration: float, repeats: int) -> dict:
    """{case: (cpu s, wall s) per simulated second}, fastest of `repeats`, interleaved."""
    best = {case: (float("inf"), float("inf")) for case in cases}
    for _ in range(repeats):
        for case in cases:
            _, simulator = _station_case(*case)
            t = simulator.get_context().get_time()
            cpu0, wall0 = time.process_time(), time.perf_counter()
            simulator.AdvanceTo(t + duration)
            cpu, wall = (time.process_time() - cpu0) / duration, (time.perf_counter() - wall0) / duration
            best[case] = (min(best[case][0], cpu), min(best[case][1], wall))
    return best


def _render_ms(frames: int):
    from dexter_drake.diagrams.station import make_station
    from dexter_drake.resources import set_positions
    from dexter_drake.scenario import resolve_scenario

    station = make_station(resolve_scenario("station"))
    context = station.diagram.CreateDefaultContext()
    station.hold(context)
    sensor = station.diagram.GetSubsystemByName("left_camera").GetSubsystemByName("rgbd_sensor")
    sensor_context = sensor.GetMyContextFromRoot(context)
    plant_context = station.plant_context(context)
    head = station.info.resources["head"]
    colour, depth = [], []
    for k in range(frames + 1):
        set_positions(station.plant, plant_context, head, head.home + [0.002 * k, 0.0, 0.0, 0.0])
        t0 = time.process_time()
        sensor.color_image_output_port().Eval(sensor_context)
        t1 = time.process_time()
        sensor.depth_image_32F_output_port().Eval(sensor_context)
        t2 = time.process_time()
        if k:  # the first render builds the pipeline
            colour.append(t1 - t0)
            depth.append(t2 - t1)
    return 1e3 * float(np.median(colour)), 1e3 * float(np.median(depth))


def run(quick: bool) -> list[dict]:
    """Measures the station; returns benchmark rows (see bench/run.py)."""
    from dexter_drake.diagrams.station import make_station
    from dexter_drake.scenario import resolve_scenario

    pin_one_core()
    duration, repeats, frames = (0.5, 1, 10) if quick else (1.5, 3, 40)
    start = time.perf_counter()
    make_station(resolve_scenario("station"))
    build_s = time.perf_counter() - start
    cases = ((False, False), (True, False), (True, True), (True, True, False))
    cost = _cost_per_sim_second(cases, duration, repeats)
    (a, a_wall), (b, b_wall), (c, c_wall), (c2, c2_wall) = (cost[case] for case in cases)
    colour_ms, depth_ms = _render_ms(frames)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return [
        {"name": "rtf (a) plant alone", "value": 1.0 / a, "unit": "sim s / cpu s"},
        {"name": "rtf (b) + motor units", "value": 1.0 / b, "unit": "sim s / cpu s"},
        {"name": "rtf (c) + cameras at 10 Hz", "value": 1.0 / c, "unit": "sim s / cpu s"},
        {"name": "rtf (c') cameras, colour only (sample_depth: false)", "value": 1.0 / c2,
         "unit": "sim s / cpu s"},
        {"name": "wall rtf (a) plant alone", "value": 1.0 / a_wall, "unit": "sim s / wall s"},
        {"name": "wall rtf (b) + motor units", "value": 1.0 / b_wall, "unit": "sim s / wall s"},
        {"name": "wall rtf (c) + cameras at 10 Hz", "value": 1.0 / c_wall, "unit": "sim s / wall s"},
        {"name": "cost (b)/(a)", "value": b / a, "unit": "ratio", "baseline": a, "ratio": b / a,
         "target": "<= 1.3"},
        {"name": "cost (c)/(a)", "value": c / a, "unit": "ratio", "baseline": a, "ratio": c / a,
         "target": "<= 2"},
        {"name": "cost (c')/(a), colour only", "value": c2 / a, "unit": "ratio", "baseline": a,
         "ratio": c2 / a, "target": "<= 2"},
        {"name": "render colour per camera frame", "value": colour_ms, "unit": "cpu ms"},
        {"name": "render depth per camera frame", "value": depth_ms, "unit": "cpu ms"},
        {"name": "render per camera frame (colour + depth)", "value": colour_ms + depth_ms, "unit": "cpu ms"},
        {"name": "build station", "value": build_s, "unit": "s"},
        {"name": "peak memory (max RSS)", "value": peak_mb, "unit": "MB"},
    ]
