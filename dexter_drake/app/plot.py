"""`dexter-drake plot DIR`: redraws every figure of an output folder.

    dexter-drake plot DIR [--scenario FILE]

DIR is an `--out` folder of `reproduce` or `explore` (DIR/<experiment>/summary.json
and trials.npz; DIR may also be one experiment's folder). Each experiment's
`fig_*.png` are drawn again from those two files with the current
`app/figures.py`: no trial is rerun. The events marked (a ball appearing or
moved) come from the shipped scenario of the experiment's name, or `--scenario`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dexter_drake.app.figures import FIGURE_NAMES, figures, scenario_events
from dexter_drake.app.result_folder import SUMMARY, verify_run, write_run
from dexter_drake.app.run_files import FIGURE_ARRAYS
from dexter_drake.errors import ConfigError
from dexter_drake.scenario import SHIPPED, resolve_scenario


def experiment_folders(root: str | Path) -> list[Path]:
    """The folders under `root` (or `root` itself) holding summary.json and trials.npz."""
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(str(root), "DIR", "no such output folder")
    candidates = [root] + sorted(p for p in root.iterdir() if p.is_dir())
    found = [p for p in candidates if (p / "summary.json").is_file() and (p / "trials.npz").is_file()]
    if not found:
        raise ConfigError(str(root), "DIR", "holds no <experiment>/summary.json with trials.npz "
                                            "(a `reproduce --out` or `explore --out` folder)")
    return found


def load_run(folder: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """(summary, per-trial arrays) of one experiment folder; ConfigError naming the file."""
    summary_path, trials_path = folder / "summary.json", folder / "trials.npz"
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ConfigError(str(summary_path), "", f"unreadable summary: {e}") from None
    for key in ("experiment", "mode", "trials", "action_names", "mean_reward", "mean_variance_change",
                "actions_before_quiescence"):
        if key not in summary:
            raise ConfigError(str(summary_path), key, "missing")
    width = summary.get("curve_bin", 1)
    if not isinstance(width, int) or isinstance(width, bool) or width < 1:
        raise ConfigError(str(summary_path), "curve_bin", f"must be a positive integer, got {width!r}")
    if width > 1 and (not isinstance(summary.get("actions"), int)
                      or len(summary["mean_reward"]) != -(-summary["actions"] // width)):
        raise ConfigError(str(summary_path), "mean_reward", f"does not hold one point per {width} actions")
    # A binned summary (a long run) is drawn from its own curves: only the small arrays are read.
    wanted = None if width == 1 else set(FIGURE_ARRAYS[2:])
    try:
        with np.load(trials_path, allow_pickle=False) as data:
            has_reward = "reward" in data.files
            arrays = {k: data[k] for k in data.files if k != "action_names" and (wanted is None or k in wanted)}
    except (OSError, ValueError) as e:
        raise ConfigError(str(trials_path), "", f"unreadable trials: {e}") from None
    if not has_reward:
        raise ConfigError(str(trials_path), "reward", "missing")
    return summary, arrays


def redraw(root: str | Path, scenario: str | None = None) -> list[Path]:
    """Redraws every figure under `root`; returns the files written."""
    written = []
    for folder in experiment_folders(root):
        summary, arrays = load_run(folder)
        name = scenario or (summary["experiment"] if summary["experiment"] in SHIPPED else None)
        events = scenario_events(resolve_scenario(name)) if name else ()
        # The figures are redrawn whatever they hold; the data must be the summary's own.
        problems = [p for p in verify_run(folder) if p.split(":")[0] not in FIGURE_NAMES]
        if problems and "lists no files" not in problems[0]:  # older folders list none
            raise ConfigError(str(folder), "files", f"not one run's whole output ({problems[0]})")
        drawn = figures(summary, arrays, events)
        files = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file() and p.name != SUMMARY}
        files.update(drawn)
        write_run(folder, files, {k: v for k, v in summary.items() if k not in ("files", "result_format_version")})
        written += [folder / file for file in drawn]
    return written


def _cmd_plot(args: argparse.Namespace) -> int:
    for path in redraw(args.folder, args.scenario):
        print(f"wrote {path}")
    return 0


def register(subparsers) -> None:
    """Adds the `plot` subcommand."""
    p = subparsers.add_parser("plot", help="redraw every figure of a reproduce/explore output folder",
                              description=__doc__.split("\n\n")[2].replace("\n", " "))
    p.add_argument("folder", metavar="DIR", help="an --out folder of reproduce or explore")
    p.add_argument("--scenario", default=None,
                   help="the scenario whose events to mark (default: the shipped one of the experiment's name)")
    p.set_defaults(func=_cmd_plot)
