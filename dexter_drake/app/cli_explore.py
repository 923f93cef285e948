"""`dexter-drake reproduce` and `dexter-drake explore`: the paper's experiments and user scenarios.

    dexter-drake reproduce [--experiment table|three-objects|novel-surprise|all] [--mode sampled]
                           [--trials 25] [--actions 100] [--seed S] [--out DIR]
                           [--jobs N] [--executor local|dask] [--scheduler ADDRESS] [--fresh] [--quiet]
    dexter-drake explore --scenario FILE [same options]

Results go to DIR/<experiment>/ (summary.json, trials.npz, fig_*.png), finished
trials to DIR/trial_store/ (a rerun takes them from there); see
`dexter_drake.app.reproduce` and `dexter_drake.app.runner`. A run ends with a
table of the headline metrics beside the paper's, the files written and the next
command (`dexter_drake.app.run_summary`; `--json`: one JSON line per experiment).
A bad scenario prints one line and exits 2 before anything is written.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dexter_drake.app.runner import add_arguments, options_from_args

EXPERIMENT_CHOICES = ("table", "three-objects", "novel-surprise", "all")
MODE_CHOICES = ("sampled", "physics", "paper")
SHIPPED_NAMES = ("table", "three-objects", "novel-surprise")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", default="sampled", choices=MODE_CHOICES,
                   help="world the explorer acts in: sampled (the paper's simulator; seconds), physics "
                   "(every trial on the simulated robot; hours) or paper (1 physics trial, the rest sampled "
                   "with a calibration fitted from it; minutes; what `make demo` runs) (default: sampled)")
    p.add_argument("--trials", type=int, default=25, help="trials per experiment (default 25)")
    p.add_argument("--actions", type=int, default=100, help="actions per trial (default 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random stream (default 0)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder: OUT/<experiment>/summary.json, trials.npz, fig_*.png, and "
                        "OUT/trial_store/ of finished trials (default: print the summary only)")
    p.add_argument("--calibration", default=None, help="sampled-world calibration YAML "
                   "(default: the shipped paper calibration)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="override an exploration field, e.g. --set normalisation=none (repeatable)")
    add_arguments(p)
    p.add_argument("--json", action="store_true",
                   help="end with one JSON line per experiment instead of the table beside the paper")
    p.add_argument("--record", default=None, metavar="FILE.html",
                   help="record the first physics trial in Meshcat as HTML (physics/paper modes)")


def _overrides(items: list[str]) -> dict[str, str]:
    from dexter_drake.errors import ConfigError

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError("--set", item[:40], "expected FIELD=VALUE")
        out[key.strip()] = value.strip()
    return out


def _report(summaries: dict, args) -> None:
    """The end of a run: a table beside the paper, the files, the next command (or JSON lines)."""
    from dexter_drake.app.run_summary import json_lines, run_summary

    print(json_lines(summaries) if args.json else run_summary(summaries, args.out, args.command), flush=True)


def _check_record(args) -> None:
    from dexter_drake.errors import ConfigError

    if args.record is None:
        return
    if not str(args.record).endswith(".html"):
        raise ConfigError("<command line>", "--record", "must be an .html file")
    if args.mode == "sampled":
        raise ConfigError("<command line>", "--record", "records a physics trial: use --mode physics or paper")


def _reproduce(args) -> int:
    from dexter_drake.app.reproduce import reproduce
    from dexter_drake.app.run_config import EXPERIMENTS

    names = list(EXPERIMENTS) if args.experiment == "all" else [args.experiment]
    _check_record(args)
    summaries = reproduce(names, args.mode, args.trials, args.actions, args.seed, args.jobs, args.out,
                          args.calibration, _overrides(args.overrides), record=args.record,
                          options=options_from_args(args))
    _report(summaries, args)
    return 0


def _explore(args) -> int:
    from dexter_drake.app.reproduce import explore

    _check_record(args)
    s = explore(args.scenario, args.mode, args.trials, args.actions, args.seed, args.jobs, args.out,
                args.calibration, _overrides(args.overrides), record=args.record,
                options=options_from_args(args))
    _report({s["experiment"]: s}, args)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("reproduce", help="run the paper's three experiments",
                              description="Reproduce Hart (2009) Sec. IV: table, three-objects, novel-surprise.")
    p.add_argument("--experiment", default="all", choices=EXPERIMENT_CHOICES,
                   help="which of the paper's experiments (Sec. IV) to run (default: all)")
    _common(p)
    p.set_defaults(func=_reproduce)
    p = subparsers.add_parser("explore", help="run a model exploration program on a scenario file",
                              description="Explore a user scenario (YAML) like the paper's experiments.")
    p.add_argument("--scenario", required=True,
                   help="scenario YAML file, or a shipped name (" + ", ".join(SHIPPED_NAMES) + ")")
    _common(p)
    p.set_defaults(func=_explore)


