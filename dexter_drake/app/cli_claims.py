"""`dexter-drake claims`: the paper's claims judged over many seeds.

    dexter-drake claims [--experiment table|three-objects|novel-surprise|all] [--seeds 0-19]
                        [--trials 25] [--actions 100] [--mode sampled|paper|physics]
                        [--jobs N] [--executor local|dask] [--out DIR] [--set FIELD=VALUE]

Prints the claims table and, with --out, writes DIR/claims.json (see
`dexter_drake.app.claims`).
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from dexter_drake.app.runner import add_arguments, options_from_args

EXPERIMENT_CHOICES = ("table", "three-objects", "novel-surprise", "all")


def _cmd_claims(args: argparse.Namespace) -> int:
    from dexter_drake.app.claims import parse_seeds, run_claims, table
    from dexter_drake.app.cli_explore import _overrides
    from dexter_drake.app.run_config import EXPERIMENTS

    seeds = parse_seeds(args.seeds)
    if args.ablation:
        return _ablation(args, seeds)
    names = list(EXPERIMENTS) if args.experiment == "all" else [args.experiment]
    command = (f"dexter-drake claims --experiment {args.experiment} --seeds {args.seeds} --trials {args.trials} "
               f"--actions {args.actions} --mode {args.mode}"
               + "".join(f" --set {shlex.quote(o)}" for o in args.overrides))
    result = run_claims(names, seeds, args.mode, args.trials, args.actions, args.jobs, args.out,
                        _overrides(args.overrides), show_progress=not args.quiet, command=command,
                        options=options_from_args(args))
    print(table(result["claims"]))
    if args.out is not None:
        print(f"wrote {Path(args.out) / 'claims.json'}")
    return 0


def _ablation(args: argparse.Namespace, seeds) -> int:
    """--ablation readings|tuning: every candidate's claims on the seeds, to DIR/ablation.json."""
    from dexter_drake.app.claims import READINGS, _finite, ablation, table, tune
    from dexter_drake.atomic_io import write_json

    if args.ablation == "tuning":
        result = tune(seeds, args.trials, args.actions, args.jobs, show_progress=not args.quiet)
        stages = (result["stage1_readings"], result["stage2_q_and_filter"])
    else:
        result = ablation(READINGS, seeds, args.trials, args.actions, args.jobs, show_progress=not args.quiet)
        stages = (result,)
    for stage in stages:
        for name, row in stage["rows"].items():
            print(f"== {name} {row['overrides']} score {row['score']}")
            print(table(row["claims"]))
        print(f"best: {stage['best']}")
    result["command"] = (f"dexter-drake claims --ablation {args.ablation} --seeds {args.seeds} "
                         f"--trials {args.trials} --actions {args.actions}")
    if args.out is not None:
        write_json(Path(args.out) / f"ablation_{args.ablation}.json", _finite(result))
        print(f"wrote {Path(args.out) / f'ablation_{args.ablation}.json'}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("claims", help="judge every claim of the paper over many seeds",
                              description="Runs the experiments on every seed and judges each of the paper's "
                              "claims: estimate, 95 % bootstrap interval, seeds holding, one-sided test "
                              "(Holm-corrected), verdict.")
    p.add_argument("--experiment", default="all", choices=EXPERIMENT_CHOICES, help="default: all")
    p.add_argument("--seeds", default="0-19", help="a range A-B or a list, e.g. 0-19 or 0,3,7 (default 0-19)")
    p.add_argument("--trials", type=int, default=25, help="trials per experiment and seed (default 25)")
    p.add_argument("--actions", type=int, default=100, help="actions per trial (default 100)")
    p.add_argument("--mode", default="sampled", choices=("sampled", "paper", "physics"),
                   help="sampled (the plain loop, fast), paper or physics (the robot; slow)")
    p.add_argument("--out", type=Path, default=None, help="folder for claims.json (default: print only)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="override an exploration field (an ablation row), repeatable")
    p.add_argument("--ablation", default=None, choices=("readings", "tuning"),
                   help="instead of one run: every reading of the mechanism (readings), or the declared "
                   "two-stage tuning of the reading, initial Q and the rate filter (tuning); sampled mode, "
                   "all experiments; writes DIR/ablation_<name>.json")
    add_arguments(p)
    p.set_defaults(func=_cmd_claims)
