"""Control-layer benchmark: cost per controller step, perception per stereo frame, and the layer's overhead.

Rows:
    * `step.<key>`: CPU ms per evaluation of each controller's output (its law,
      its kinematics and the damped pseudo-inverse), at the shipped scenario's
      home posture with the ball in view;
    * `perception.stereo_frame`: CPU ms per stereo frame (both 320 x 240
      images to HSV once, three colour classes segmented, blobs,
      triangulation, volume, velocities);
    * `station_alone`, `station_with_control`: CPU s per simulated second of the
      station (motor units, cameras at 10 Hz) holding still, and of the station
      with the control layer running track and reach on the red ball; `ratio`
      is their quotient.

CPU time of this process (time.process_time), not wall time: the machine is
shared. The fastest of `repeats` runs counts.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("LP_NUM_THREADS", "1")


def _cpu(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        fn()
        best = min(best, time.process_time() - start)
    return best


def run(quick: bool = False) -> list[dict]:
    from pydrake.systems.analysis import Simulator

    from dexter_drake.diagrams.control import make_controlled_station
    from dexter_drake.diagrams.station import make_station
    from dexter_drake.scenario import resolve_scenario

    scenario = resolve_scenario("station")
    seconds = 0.5 if quick else 2.0
    repeats = 1 if quick else 3
    evals = 20 if quick else 100
    rows: list[dict] = []

    cs = make_controlled_station(scenario, colours=["red"])
    simulator = Simulator(cs.diagram)
    context = simulator.get_mutable_context()
    cs.initialize_inputs(context)
    cs.set_positions(context, "head", [0.35, -0.78])  # the red ball in both images
    simulator.Initialize()
    simulator.AdvanceTo(0.25)  # perception has a frame

    # Cost per controller step: a time change invalidates the cached result.
    for key, ctrl in cs.controllers.items():
        cs.enable(context, key, True)
        sub = ctrl.GetMyContextFromRoot(context)
        port = ctrl.GetOutputPort("delta_tau")

        def step(port=port, sub=sub):
            for k in range(evals):
                context.SetTime(0.25 + 1e-6 * (k + 1))
                port.Eval(sub)

        rows.append({"name": f"step.{key}", "value": 1e3 * _cpu(step, repeats) / evals, "unit": "ms",
                     "controller": ctrl.controller_name})
        cs.enable(context, key, False)

    # Perception per stereo frame at 320 x 240, on the images just rendered.
    from dexter_drake.colours import colour
    from dexter_drake.systems.perception import StereoPerception

    cam = cs.station.info.cameras["left_camera"]
    per = StereoPerception([colour(c) for c in ("red", "yellow", "blue")], cam.pinhole, 0.1)
    pctx = per.CreateDefaultContext()
    head = cs.head.kinematics
    hctx = head.GetMyContextFromRoot(context)
    for s in ("left", "right"):
        per.GetInputPort(f"{s}_image").FixValue(pctx, cs.diagram.GetOutputPort(f"{s}_camera.rgb_image").Eval(context))
        per.GetInputPort(f"{s}_camera_pose").FixValue(pctx, head.GetOutputPort(f"{s}_camera_pose").Eval(hctx))

    def frame():
        for k in range(evals // 4 or 1):
            pctx.SetTime(1e-6 * (k + 1))  # invalidates the cached update
            per.EvalUniquePeriodicDiscreteUpdate(pctx)

    rows.append({"name": "perception.stereo_frame", "value": 1e3 * _cpu(frame, repeats) / (evals // 4 or 1),
                 "unit": "ms", "target": f"{cam.width}x{cam.height}"})

    # Station alone vs station with the control layer running (track + reach).
    station = make_station(scenario)
    s_sim = Simulator(station.diagram)
    s_ctx = s_sim.get_mutable_context()
    station.hold(s_ctx)

    def alone():
        s_ctx.SetTime(0.0)
        s_sim.Initialize()
        s_sim.AdvanceTo(seconds)

    def controlled():
        context.SetTime(0.0)
        cs.initialize_inputs(context)
        cs.set_positions(context, "head", [0.35, -0.78])
        cs.set_positions(context, "right_arm", cs.station.info.resources["right_arm"].home)
        cs.enable(context, "track.red", True)
        cs.enable(context, "reach.red", True)
        simulator.Initialize()
        simulator.AdvanceTo(seconds)

    t_alone, t_ctrl = float("inf"), float("inf")
    for _ in range(repeats):  # interleaved, fastest counts
        t_alone = min(t_alone, _cpu(alone, 1))
        t_ctrl = min(t_ctrl, _cpu(controlled, 1))
    base = t_alone / seconds
    rows.append({"name": "station_alone", "value": base, "unit": "cpu s / sim s"})
    rows.append({"name": "station_with_control", "value": t_ctrl / seconds, "unit": "cpu s / sim s",
                 "baseline": base, "ratio": (t_ctrl / seconds) / base})
    return rows
