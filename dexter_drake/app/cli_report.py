"""`dexter-drake report`: docs/results.md from result folders; the `exploration` graph target.

    dexter-drake report [--sampled DIR] [--paper DIR] [--physics DIR] [--claims DIR ...] [--out docs/results.md]
    dexter-drake graph exploration [--scenario three-objects] --out FILE.svg

Each DIR is an `--out` folder of `dexter-drake reproduce` in that mode. See
`dexter_drake.app.report`.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def _exploration_diagram(scenario: str | None):
    """The full exploration diagram (station, perception, schemas, memories, explorer,
    robot world, director) of a scenario (default: three-objects)."""
    from dexter_drake.diagrams.exploration import build_exploration
    from dexter_drake.app.run_config import explorer_config
    from dexter_drake.sampled_world import paper_calibration
    from dexter_drake.scenario import resolve_scenario

    sc = resolve_scenario(scenario or "three-objects")
    config, model_config = explorer_config(sc, str(scenario or "three-objects"))
    return build_exploration(sc, paper_calibration(), config, model_config, 0, 0).diagram


def _register_graph_targets() -> None:
    from dexter_drake.app.cli_station import register_graph_target

    register_graph_target("exploration", _exploration_diagram)


def _cmd_report(args: argparse.Namespace) -> int:
    from dexter_drake.app.report import write_report

    folders = {m: getattr(args, m) for m in ("sampled", "paper", "physics") if getattr(args, m)}
    claims = {Path(c).name: c for c in args.claims}
    write_report(folders, args.out, claims)
    print(f"wrote {args.out}")
    return 0


def register(subparsers) -> None:
    _register_graph_targets()
    p = subparsers.add_parser("report", help="write docs/results.md from result folders",
                              description="Sets sampled, paper-mode and physics results beside the paper's.")
    p.add_argument("--sampled", type=Path, default=None, help="a `reproduce --mode sampled --out` folder")
    p.add_argument("--paper", type=Path, default=None, help="a `reproduce --mode paper --out` folder")
    p.add_argument("--physics", type=Path, default=None, help="a `reproduce --mode physics --out` folder")
    p.add_argument("--claims", type=Path, action="append", default=[],
                   help="a `dexter-drake claims --out` folder (repeatable; named by its folder name)")
    p.add_argument("--out", type=Path, default=Path("docs/results.md"), help="the Markdown file to write "
                   "(with no folder given, rebuilt from the runs committed beside it)")
    p.set_defaults(func=_cmd_report)
