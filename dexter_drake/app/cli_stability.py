"""`dexter-drake stability`: the control basis's stability report.

Builds each controller's and composite's closed loop (controller, motor-unit
model, kinematics), linearises it at its attractor with Drake's `Linearize`
and checks phi as a Lyapunov function (SOS where the loop is polynomial, a
dense sampled check elsewhere); see `dexter_drake.app.stability`.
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
    parser.add_argument("--json", action="store_true",
                        help="print a JSON list of {controller, method, stable, verdict, margin, region, ...}")
    parser.add_argument("--only", nargs="+", metavar="NAME", default=None,
                        help="analyse only these: saccade track reach touch SEARCHTRACK REACHTOUCH")
    parser.add_argument("--samples", type=int, default=None, metavar="N",
                        help="samples per sampled Lyapunov check (default: the module's)")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from dexter_drake.app import stability
    from dexter_drake.app.cli import UsageError

    if args.only:
        unknown = [name for name in args.only if name not in stability.ANALYSES]
        if unknown:
            raise UsageError(f"--only: unknown analysis {', '.join(unknown)}; "
                             f"known: {', '.join(stability.ANALYSES)}")
    if args.samples is not None and args.samples < 1:
        raise UsageError("--samples must be >= 1")
    results = stability.report(args.only, args.samples)
    if args.json:
        json.dump([r.to_json() for r in results], sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(stability.format_table(results))
    return 0 if all(r.stable for r in results) else 1
