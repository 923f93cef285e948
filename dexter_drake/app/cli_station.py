"""`dexter-drake graph` and `dexter-drake view`: look at a diagram.

    dexter-drake graph station --out station.svg [--depth N] [--scenario FILE]
    dexter-drake view station [--scenario FILE] [--duration S] [--record FILE.html]
                              [--images DIR] [--hold | --no-hold] [--sliders]

`graph` writes a diagram's graph as .svg, .png (both need graphviz's `dot`) or
.dot. `view` simulates the station in Meshcat (printing its URL), seen from the
front, and keeps the server up until Ctrl+C; `--record` writes Meshcat's
self-contained HTML replay instead (and exits), `--images` the left and right
camera images (PNG) at the end; `--sliders` poses the robot with Drake's
JointSliders.

Diagram targets live in `GRAPH_TARGETS` (name -> builder); other modules add
theirs with `register_graph_target` (e.g. "exploration", "schema reachtouch").
pydrake is imported inside functions so that `--help` stays fast.
"""

from __future__ import annotations

import argparse
import io
import logging
import signal
import time
from pathlib import Path
from typing import Callable

from dexter_drake.errors import ConfigError

# name -> function(scenario_or_None) -> Diagram. Keys may hold spaces
# ("schema reachtouch"): the command line joins the target words.
GRAPH_TARGETS: dict[str, Callable[[str | None], object]] = {}
GRAPH_FORMATS = (".svg", ".png", ".dot")
#: Targets drawn to a depth by default (the whole exploration diagram nested to the
#: leaves is about 9,300 pt wide).
DEFAULT_DEPTH = {"exploration": 1}
#: Targets laid out top to bottom by default: the exploration diagram's ~50 blocks in
#: one flat level are 8,300 pt wide left to right and about square top to bottom.
DEFAULT_RANK = {"exploration": "TB"}
#: How long each JointSliders.Run call lasts before Ctrl+C is checked, s.
SLIDER_SLICE_S = 1.0


class _GraphHelpFormatter(argparse.HelpFormatter):
    """Lists the graph targets as they are when help is printed (modules register theirs
    after the `graph` parser is made)."""

    def _get_help_string(self, action):
        if action.dest == "target":
            return "what to draw: " + ", ".join(sorted(GRAPH_TARGETS))
        return super()._get_help_string(action)


def register_graph_target(name: str, build: Callable[[str | None], object]) -> None:
    """Makes `dexter-drake graph NAME` draw the Diagram that `build(scenario)` returns.

    Args:
        name: the target's words joined by single spaces, e.g. "schema reachtouch".
        build: takes the `--scenario` value (a shipped name, a path or None) and
            returns a built Diagram.
    """
    GRAPH_TARGETS[name] = build


def _station_diagram(scenario: str | None):
    from dexter_drake.diagrams.station import make_station
    from dexter_drake.scenario import resolve_scenario

    return make_station(resolve_scenario(scenario or "station")).diagram


register_graph_target("station", _station_diagram)


def diagram_graph_bytes(diagram, suffix: str, depth: int | None = None, rank: str | None = None) -> bytes:
    """The diagram's graph in the format named by `suffix` (".svg", ".png", ".dot").

    `rank`: the layout direction, "LR" (Drake's, left to right) or "TB" (top to
    bottom: a wide, flat diagram becomes about square; its ranks are set 0.25 in apart
    instead of graphviz's 0.5 in, since the blocks' port tables already separate them).
    """
    dot = diagram.GetGraphvizString() if depth is None else diagram.GetGraphvizString(max_depth=depth)
    if rank is not None:
        dot = dot.replace("rankdir=LR", f"rankdir={rank}" + ("; ranksep=0.25" if rank == "TB" else ""), 1)
    if suffix == ".dot":
        return dot.encode("utf-8")
    import pydot

    (graph,) = pydot.graph_from_dot_data(dot)
    return graph.create_svg() if suffix == ".svg" else graph.create_png()


def _cmd_graph(args: argparse.Namespace) -> int:
    from dexter_drake.atomic_io import write_bytes

    target = " ".join(args.target)
    if target not in GRAPH_TARGETS:
        raise ConfigError("<command line>", "target",
                          f"unknown graph target {target!r}; known: {', '.join(sorted(GRAPH_TARGETS))}")
    out = Path(args.out)
    if out.suffix not in GRAPH_FORMATS:
        raise ConfigError("<command line>", "--out",
                          f"unknown format {out.suffix!r}; use one of {', '.join(GRAPH_FORMATS)}")
    depth = args.depth if args.depth is not None else DEFAULT_DEPTH.get(target, -1)
    if depth < -1:
        raise ConfigError("<command line>", "--depth", f"must be >= 0 (or -1: everything), got {depth}")
    diagram = GRAPH_TARGETS[target](args.scenario)
    rank = args.rank or DEFAULT_RANK.get(target)
    write_bytes(out, diagram_graph_bytes(diagram, out.suffix, None if depth == -1 else depth, rank))
    print(f"wrote {out}")
    return 0


def png_bytes(rgba) -> bytes:
    """PNG encoding of an (h, w, 3 or 4) uint8 image array."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import image as mpimg

    buffer = io.BytesIO()
    mpimg.imsave(buffer, rgba, format="png")
    return buffer.getvalue()


def _cmd_view(args: argparse.Namespace) -> int:
    import numpy as np
    from pydrake.geometry import StartMeshcat
    from pydrake.systems.analysis import Simulator

    from dexter_drake.atomic_io import write_bytes, write_text
    from dexter_drake.diagrams.station import make_station
    from dexter_drake.scenario import resolve_scenario

    if args.target != "station":
        raise ConfigError("<command line>", "target", f"unknown view target {args.target!r}; known: station")
    if not args.duration > 0.0:
        raise ConfigError("<command line>", "--duration", f"must be > 0 s, got {args.duration}")
    if args.rate < 0.0:
        raise ConfigError("<command line>", "--rate", f"must be >= 0, got {args.rate}")
    if args.sliders and (args.record or args.images):
        raise ConfigError("<command line>", "--sliders", "poses the robot by hand: give it without "
                                                         "--record and --images")
    scenario = resolve_scenario(args.scenario or "station")
    meshcat = StartMeshcat()
    print(f"meshcat: {meshcat.web_url()}", flush=True)
    if args.sliders:
        return _pose_with_sliders(make_station(scenario, meshcat, cameras=False), meshcat)
    station = make_station(scenario, meshcat, cameras=args.images is not None,
                           contact_visualizer=True)
    context = station.diagram.CreateDefaultContext()
    station.hold(context)
    simulator = Simulator(station.diagram, context)
    simulator.set_target_realtime_rate(args.rate)
    if args.record:
        meshcat.StartRecording(set_visualizations_while_recording=False)
    simulator.Initialize()
    simulator.AdvanceTo(args.duration)
    if args.record:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        write_text(args.record, meshcat.StaticHtml())
        print(f"wrote {args.record} (opens in any browser, no server needed)")
    if args.images is not None:
        out = Path(args.images)
        for name in station.info.cameras:
            image = station.diagram.GetOutputPort(f"{name}.rgb_image").Eval(context)
            rgb = np.array(image.data, copy=True)[:, :, :3]
            write_bytes(out / f"{name}.png", png_bytes(rgb))
            print(f"wrote {out / f'{name}.png'}")
    hold = args.hold if args.hold is not None else not (args.record or args.images)
    if hold:
        serve_until_interrupted(meshcat, f"simulated {args.duration:g} s")
    return 0


def listen_for_ctrl_c() -> None:
    """Ctrl+C raises KeyboardInterrupt even where the process started with SIGINT ignored
    (as a shell's background job does), since these commands promise that Ctrl+C ends them."""
    signal.signal(signal.SIGINT, signal.default_int_handler)


def serve_until_interrupted(meshcat, what: str) -> None:
    """Keeps the Meshcat server (and its URL) up until Ctrl+C, saying so first."""
    listen_for_ctrl_c()
    try:
        print(f"{what}; Meshcat keeps serving {meshcat.web_url()} until you press Ctrl+C", flush=True)
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        print("stopped the Meshcat server", flush=True)


def with_joint_sliders(station, meshcat):
    """(Diagram, JointSliders): the station beside Drake's JointSliders on its plant (a
    slider per joint position, named "<joint>/<model instance>")."""
    from pydrake.multibody.meshcat import JointSliders
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    sliders = builder.AddNamedSystem("joint_sliders", JointSliders(meshcat, station.plant))
    return builder.Build(), sliders


def _pose_with_sliders(station, meshcat) -> int:
    """Drake's JointSliders for every joint of the station's plant (each resource's joints,
    and the balls' free joints): moving a slider poses the robot kinematically (no
    simulation). Runs until Meshcat's Stop button (or Escape) or Ctrl+C."""
    diagram, sliders = with_joint_sliders(station, meshcat)
    print(f"{len(meshcat.GetSliderNames())} joint sliders in Meshcat's control panel; "
          "press Stop there (or Escape) or Ctrl+C here to end", flush=True)
    # JointSliders.Run blocks in C++, where Ctrl+C is not seen: run it in slices; a
    # slice that ends before its time is the Stop button.
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    listen_for_ctrl_c()
    try:
        while True:
            started = time.monotonic()
            sliders.Run(diagram, timeout=SLIDER_SLICE_S)
            drake_log.setLevel(logging.WARNING)  # its "press Stop" line once, not every slice
            if time.monotonic() - started < 0.9 * SLIDER_SLICE_S:
                break
    except KeyboardInterrupt:
        pass
    finally:
        drake_log.setLevel(level)
    print("stopped the Meshcat server", flush=True)
    return 0


def register(subparsers) -> None:
    """Adds the `graph` and `view` subcommands."""
    graph = subparsers.add_parser("graph", help="write a diagram's graph (.svg, .png, .dot)",
                                  description="Writes the graph of a Drake Diagram.",
                                  formatter_class=_GraphHelpFormatter)
    graph.add_argument("target", nargs="+", help="what to draw: (the registered targets)")
    graph.add_argument("--out", required=True, help="output file: .svg, .png or .dot")
    graph.add_argument("--depth", type=int, default=None,
                       help="nesting depth to draw (0: one block; -1: everything; default: "
                            + ", ".join(f"{d} for {t}" for t, d in sorted(DEFAULT_DEPTH.items()))
                            + ", everything otherwise)")
    graph.add_argument("--rank", choices=("LR", "TB"), default=None,
                       help="layout direction: LR left to right, TB top to bottom (default: "
                            + ", ".join(f"{r} for {t}" for t, r in sorted(DEFAULT_RANK.items())) + ", LR otherwise)")
    graph.add_argument("--scenario", default=None, help="a shipped scenario name or a YAML file")
    graph.set_defaults(func=_cmd_graph)

    view = subparsers.add_parser(
        "view", help="simulate a diagram shown in Meshcat",
        description="Simulates the station in Meshcat, seen from the front. A live view keeps "
                    "the Meshcat server (its printed URL) up until Ctrl+C; with --record it writes "
                    "a self-contained HTML replay and exits.")
    view.add_argument("target", choices=["station"], help="what to simulate")
    view.add_argument("--scenario", default=None, help="a shipped scenario name or a YAML file")
    view.add_argument("--duration", type=float, default=3.0, help="simulated time, s (default 3)")
    view.add_argument("--record", default=None, metavar="FILE.html",
                      help="write Meshcat's self-contained HTML replay here")
    view.add_argument("--images", default=None, metavar="DIR",
                      help="write the left and right camera images (PNG) here at the end")
    view.add_argument("--rate", type=float, default=1.0,
                      help="target real-time rate (0: as fast as possible; default 1)")
    view.add_argument("--hold", action=argparse.BooleanOptionalAction, default=None,
                      help="keep the Meshcat server up after the simulation until Ctrl+C (default: "
                           "yes for a live view, no with --record or --images)")
    view.add_argument("--sliders", action="store_true",
                      help="pose the robot by hand with Drake's JointSliders, one per joint of "
                           "every resource (no simulation); until Stop or Ctrl+C")
    view.set_defaults(func=_cmd_view)

