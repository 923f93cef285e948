"""Run one control-basis controller (or a composite) on the simulated Dexter and print its predicate.

Builds the station with its control layer (diagrams.control), enables the
controllers named on the command line (e.g. `track.red`, `reach.red`,
`saccade`, `touch`; several at once compose by priority: tracks before the
saccade on the head, touch before reach on the arm and hand), simulates, and
prints each controller's predicate (X, -, 0, 1) and potential every 0.2 s; with
the track, the red ball's distance from each image's centre at the end.

    python examples/run_controller.py track.red reach.red --duration 4 [--meshcat] [--ball X Y]
    python examples/run_controller.py saccade track.red          # SEARCHTRACK
"""

from __future__ import annotations

import argparse
import math

#: Heights of the cameras (home) and of the table top, m: the start tilt's estimate.
HEAD_HEIGHT = 1.5
TABLE_HEIGHT = 0.75


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("controllers", nargs="+", help="controller keys, e.g. track.red reach.red")
    parser.add_argument("--scenario", default="station", help="shipped scenario name or YAML file")
    parser.add_argument("--duration", type=float, default=4.0, help="simulated time, s")
    parser.add_argument("--ball", type=float, nargs=2, default=(0.80, 0.20), metavar=("X", "Y"),
                        help="put the red ball here on the table first, m (default 0.80 0.20: where "
                             "the head can centre it; nearer than about 0.7 m it sits below the "
                             "tilt range, -45 deg, and the track stops at the limit)")
    parser.add_argument("--head", type=float, nargs=2, default=None, metavar=("PAN", "TILT"),
                        help="initial head posture, rad (default: 0.25 rad to the side of the ball, "
                             "inside the joint limits; vergence starts neutral)")
    parser.add_argument("--meshcat", action="store_true", help="show the simulation in Meshcat")
    args = parser.parse_args()

    from pydrake.systems.analysis import Simulator

    from dexter_drake.diagrams.control import make_controlled_station
    from dexter_drake.scenario import resolve_scenario

    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
    cs = make_controlled_station(resolve_scenario(args.scenario), meshcat)
    unknown = [k for k in args.controllers if k not in cs.keys]
    if unknown:
        parser.error(f"unknown controller {', '.join(unknown)}; known: {', '.join(cs.keys)}")
    simulator = Simulator(cs.diagram)
    context = simulator.get_mutable_context()
    cs.initialize_inputs(context)
    table = next(o for o in cs.station.info.scenario.objects if o.shape == "table")
    red = next(o for o in cs.station.info.scenario.objects if o.name == "red_ball")
    cs.station.set_object_position(context, "red_ball", [*args.ball, table.position[2] + red.size[0]])
    cs.set_positions(context, "head", args.head if args.head is not None else head_start(args.ball))
    for key in args.controllers:
        cs.enable(context, key, True)
        print(f"{key}: {cs.controller_name(key)}")
    simulator.Initialize()
    t = 0.0
    while t < args.duration - 1e-9:
        t = min(args.duration, t + 0.2)
        simulator.AdvanceTo(t)
        cells = [f"{k}={cs.predicate(context, k).symbol} phi={cs.phi(context, k):.4g}" for k in args.controllers]
        print(f"t={t:4.1f}s  " + "  ".join(cells))
    if any(k.startswith("track.red") for k in args.controllers):
        print(red_ball_offsets(cs, context))
    return 0


def head_start(ball) -> tuple[float, float]:
    """A head pose (pan, tilt; rad) 0.25 rad of pan beside the ball on the table, the tilt
    looking at it but kept 0.1 rad inside the tilt range (-0.785..0.524 rad)."""
    x, y = ball
    pan = math.atan2(y, x) + 0.25
    tilt = -math.atan2(HEAD_HEIGHT - TABLE_HEIGHT, math.hypot(x, y))
    return pan, min(max(tilt, -0.785 + 0.1), 0.524 - 0.1)


def red_ball_offsets(cs, context) -> str:
    """The red ball's distance from each image's centre, px (what the track drives to 0)."""
    from dexter_drake import perception as P

    parts = []
    for side in ("left", "right"):
        blob = cs.diagram.GetOutputPort(f"perception.red.{side}_blob").Eval(context)
        camera = cs.station.info.cameras[f"{side}_camera"]
        if blob[P.BLOB_FOUND] < 0.5:
            parts.append(f"{side}: not in view")
            continue
        du, dv = blob[P.BLOB_U] - camera.cx, blob[P.BLOB_V] - camera.cy
        parts.append(f"{side}: {math.hypot(du, dv):.1f} px (du {du:+.1f}, dv {dv:+.1f})")
    return "red ball from the image centre: " + "; ".join(parts)


if __name__ == "__main__":
    raise SystemExit(main())
