"""`dexter-drake report`: a results page from result folders; the `exploration` graph target.

    dexter-drake report [--sampled DIR] [--paper DIR] [--physics DIR] [--claims DIR ...] [--out FILE.md] [--force]
    dexter-drake graph exploration [--scenario three-objects] --out FILE.svg

Each DIR is an `--out` folder of `dexter-drake reproduce` in that mode. See
`dexter_drake.app.report`. Without `--out` the page is DIR/results.md (of the
first DIR given); a file tracked by git (e.g. the committed docs/results.md) is
overwritten only with `--force`.
"""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

from dexter_drake.errors import ConfigError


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
    given = list(folders.values()) + list(claims.values())
    # No folder: rebuild docs/results.md from the runs committed beside it (docs/results/).
    out = args.out if args.out is not None else (Path(given[0]) / "results.md" if given else Path("docs/results.md"))
    if not args.force and is_tracked(out):
        raise ConfigError(str(out), "--out", "is a file tracked by git (committed results); "
                                             "give --force to overwrite it, or another --out")
    write_report(folders, out, claims)
    print(f"wrote {out} (figures in {out.parent / out.stem}/)")
    return 0


def is_tracked(path: Path) -> bool:
    """Whether `path` is a file under git version control (False without git or a repository)."""
    path = Path(path)
    if not path.is_file():
        return False
    try:
        done = subprocess.run(["git", "ls-files", "--error-unmatch", path.name], cwd=path.resolve().parent,
                              capture_output=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return False
    return done.returncode == 0


def register(subparsers) -> None:
    _register_graph_targets()
    p = subparsers.add_parser("report", help="write a results page (Markdown) from result folders",
                              description="Sets sampled, paper-mode and physics results beside the paper's "
                                          "in one Markdown page, with the figures copied beside it.")
    p.add_argument("--sampled", type=Path, default=None, help="a `reproduce --mode sampled --out` folder")
    p.add_argument("--paper", type=Path, default=None, help="a `reproduce --mode paper --out` folder")
    p.add_argument("--physics", type=Path, default=None, help="a `reproduce --mode physics --out` folder")
    p.add_argument("--claims", type=Path, action="append", default=[],
                   help="a `dexter-drake claims --out` folder (repeatable; named by its folder name)")
    p.add_argument("--out", type=Path, default=None,
                   help="the Markdown file to write (default: results.md in the first folder given; with no "
                   "folder, docs/results.md rebuilt from the runs committed under docs/results/)")
    p.add_argument("--force", action="store_true",
                   help="overwrite --out even when git tracks it (e.g. docs/results.md)")
    p.set_defaults(func=_cmd_report)
