"""`dexter-drake stability [--scenario FILE] [--json]`: the control basis's stability report.

Builds each controller's and composite's closed loop with the control layers'
own builders from the scenario's `control:` block (the loops the experiments
run), linearises it at its attractor with Drake's `Linearize` and checks phi as
a Lyapunov function (SOS where the loop is polynomial, a dense sampled check
elsewhere); see `dexter_drake.app.stability`. Each row reports the period and
gains analysed. Imports are inside `_run` so that `--help` stays fast.
"""

from __future__ import annotations

import argparse
import json
import sys


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "stability", help="stability report of every controller and composite",
        description="Linearises each closed loop at its attractor (Drake's Linearize) and checks phi "
                    "as a Lyapunov function. Exit status 1 if any result is not 'stable'.")
    parser.add_argument("--scenario", default=None, metavar="FILE",
                        help="a shipped scenario name or a YAML file whose control: block is analysed "
                             "(default: the shipped station scenario)")
    parser.add_argument("--json", action="store_true",
                        help="print a JSON list, one object per loop: {name, period_s, gains, stable, "
                             "eigenvalues, controller, method, verdict, margin, region, ...}")
    parser.add_argument("--only", nargs="+", metavar="NAME", default=None,
                        help="analyse only these: saccade track reach touch SEARCHTRACK REACHTOUCH")
    parser.add_argument("--samples", type=int, default=None, metavar="N",
                        help="samples per sampled Lyapunov check (default: the module's)")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from dexter_drake.app import stability
    from dexter_drake.app.cli import UsageError
    from dexter_drake.scenario import resolve_scenario

    if args.only:
        unknown = [name for name in args.only if name not in stability.ANALYSES]
        if unknown:
            raise UsageError(f"--only: unknown analysis {', '.join(unknown)}; "
                             f"known: {', '.join(stability.ANALYSES)}")
    if args.samples is not None and args.samples < 1:
        raise UsageError("--samples must be >= 1")
    scenario = resolve_scenario(args.scenario or stability.DEFAULT_SCENARIO)
    results = stability.report(args.only, args.samples, scenario)
    if args.json:
        json.dump([r.to_json() for r in results], sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(stability.format_table(results))
    return 0 if all(r.stable for r in results) else 1
