"""Run one control-basis controller (or a composite) on the simulated Dexter and print its predicate.

Builds the station with its control layer (diagrams.control), enables the
controllers named on the command line (e.g. `track.red`, `reach.red`,
`saccade`, `touch`; several at once compose by priority: tracks before the
saccade on the head, touch before reach on the arm and hand), simulates, and
prints each controller's predicate (X, -, 0, 1) and potential every 0.2 s.

    python examples/run_controller.py track.red reach.red --duration 4 [--meshcat]
    python examples/run_controller.py saccade track.red          # SEARCHTRACK
"""

from __future__ import annotations

import argparse


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("controllers", nargs="+", help="controller keys, e.g. track.red reach.red")
    parser.add_argument("--scenario", default="station", help="shipped scenario name or YAML file")
    parser.add_argument("--duration", type=float, default=4.0, help="simulated time, s")
    parser.add_argument("--head", type=float, nargs=2, default=(0.35, -0.78), metavar=("PAN", "TILT"),
                        help="initial head posture, rad (vergence starts neutral)")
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
    cs.set_positions(context, "head", args.head)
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
