"""Build the Dexter station in a script, simulate it, view it and export its graph.

The station Diagram (plant, motor units, head cameras, load cells) is built
from a typed scenario; its inputs are one joint-position command per resource.
This script holds the home posture, then bends both elbows by 0.3 rad, and
writes the diagram graph and the two camera images.

    python examples/build_station.py --out out/example [--meshcat] [--scenario FILE]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="station", help="shipped scenario name or YAML file")
    parser.add_argument("--out", default="out/example", help="folder for the graph and images")
    parser.add_argument("--duration", type=float, default=2.0, help="simulated time, s")
    parser.add_argument("--meshcat", action="store_true", help="show the simulation in Meshcat")
    args = parser.parse_args()

    from pydrake.systems.analysis import Simulator

    from dexter_drake.atomic_io import write_bytes
    from dexter_drake.app.cli_station import diagram_graph_bytes, png_bytes
    from dexter_drake.diagrams.station import make_station
    from dexter_drake.scenario import resolve_scenario

    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
    station = make_station(resolve_scenario(args.scenario), meshcat)
    out = Path(args.out)
    write_bytes(out / "station.svg", diagram_graph_bytes(station.diagram, ".svg", depth=1))

    context = station.diagram.CreateDefaultContext()
    station.hold(context)  # every {resource}.position input at the home posture
    simulator = Simulator(station.diagram, context)
    simulator.Initialize()
    simulator.AdvanceTo(0.5 * args.duration)

    # Bend both elbows (joint 4) by 0.3 rad: the motor units track the step.
    for arm in ("left_arm", "right_arm"):
        q = station.info.resources[arm].home.copy()
        q[3] += 0.3
        station.diagram.GetInputPort(f"{arm}.position").FixValue(context, q)
    simulator.AdvanceTo(args.duration)

    for arm in ("left_arm", "right_arm"):
        q = station.diagram.GetOutputPort(f"{arm}.position_measured").Eval(context)
        print(f"{arm}: elbow at {q[3]:.4f} rad (commanded {station.info.resources[arm].home[3] + 0.3:.4f})")
    for camera in station.info.cameras:
        image = station.diagram.GetOutputPort(f"{camera}.rgb_image").Eval(context)
        write_bytes(out / f"{camera}.png", png_bytes(np.array(image.data)[:, :, :3]))
    forces = station.diagram.GetOutputPort("left_hand.fingertip_forces").Eval(context)
    print(f"left fingertip forces (N): {np.round(forces, 3)}")
    print(f"wrote {out}/station.svg and the camera images")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
