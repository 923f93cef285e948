"""`dexter-drake compare`: intrinsic-reward families on the paper's experiments and the traps.

    dexter-drake compare [--rewards all|r_aff,entropy_change,...] [--experiment NAME|all]
                         [--seeds 0-9] [--trials 25] [--actions 100] [--out DIR] [--jobs N]
                         [--executor local|dask] [--scheduler ADDRESS] [--fresh] [--quiet]

Writes DIR/compare.json, DIR/compare.md and DIR/fig_<experiment>.png (see
`dexter_drake.app.compare`); prints the table. Bad options print one line and exit 2
before anything runs.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from dexter_drake.app.runner import add_arguments, options_from_args


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "compare", help="compare intrinsic-reward families on the paper's experiments and the traps",
        description="Runs every reward family on every experiment (sampled world) and reports the "
        "paper's metrics and the trap metrics with 95%% bootstrap intervals and Holm-corrected "
        "permutation tests against r_aff (docs/rewards.md).")
    p.add_argument("--rewards", default="all",
                   help="comma-separated reward families, or all (default: all; r_aff is the baseline)")
    p.add_argument("--experiment", default="all",
                   help="table, three-objects, novel-surprise, noisy-tv, unreachable, drifting, "
                   "many-objects (comma-separated), or all (default)")
    p.add_argument("--seeds", default="0", help="seeds, e.g. 0-9 (default 0)")
    p.add_argument("--trials", type=int, default=25, help="trials per seed (default 25)")
    p.add_argument("--actions", type=int, default=100, help="actions per trial (default 100)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: print only)")
    add_arguments(p)
    p.set_defaults(func=_compare)


def _compare(args) -> int:
    from dexter_drake.app.compare import compare, plan, table

    checked = plan(args.rewards, args.experiment, args.seeds, args.trials, args.actions)
    command = "dexter-drake compare " + " ".join(shlex.quote(a) for a in _argv_after("compare"))
    result = compare(checked, args.jobs, args.out, command=command, options=options_from_args(args))
    print(table(result))
    return 0


def _argv_after(word: str) -> list[str]:
    """The command line after the subcommand, for the record (outputs' paths kept as given)."""
    argv = sys.argv[1:]
    return argv[argv.index(word) + 1:] if word in argv else argv
