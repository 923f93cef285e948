"""Runs the benchmarks, writes one JSON file per benchmark and prints a table.

Each module `bench/bench_<name>.py` defines `run(quick: bool) -> list[dict]`; each
dict is one row with at least `name`, `value` and `unit`, and optionally
`target` (a string such as "<= 1.3"), `baseline` and `ratio`. Results go to
`bench/results/<name>.json` (atomically).

    python -m bench.run [--only NAME ...] [--quick]

A module may set `DEFAULT = False` (a run of an hour or more, e.g. orderings):
it runs only when named with --only.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import platform
import sys
import time
from pathlib import Path

from dexter_drake.atomic_io import write_json

RESULTS = Path(__file__).resolve().parent / "results"


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return "" if value is None else str(value)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="benchmark names to run")
    parser.add_argument("--quick", action="store_true", help="smaller problem sizes")
    args = parser.parse_args(argv)
    here = str(Path(__file__).parent)
    names = sorted(m.name[len("bench_"):] for m in pkgutil.iter_modules([here])
                   if m.name.startswith("bench_"))
    if args.only:
        names = [n for n in names if n in args.only]
    else:  # a module with DEFAULT = False (a long run) runs only when named
        names = [n for n in names if getattr(importlib.import_module(f"bench.bench_{n}"), "DEFAULT", True)]
    rows_all = []
    for name in names:
        module = importlib.import_module(f"bench.bench_{name}")
        start = time.perf_counter()
        rows = module.run(quick=args.quick)
        elapsed = time.perf_counter() - start
        write_json(RESULTS / f"{name}.json", {
            "benchmark": name, "python": platform.python_version(), "machine": platform.machine(),
            "wall_time_s": elapsed, "rows": rows})
        rows_all += [dict(row, benchmark=name) for row in rows]
    headers = ["benchmark", "name", "value", "unit", "baseline", "ratio", "target"]
    table = [[_fmt(r.get(h)) for h in headers] for r in rows_all]
    widths = [max(len(h), *(len(t[i]) for t in table)) if table else len(h) for i, h in enumerate(headers)]
    print("  ".join(h.ljust(w) for h, w in zip(headers, widths)))
    for t in table:
        print("  ".join(c.ljust(w) for c, w in zip(t, widths)))
    print(f"results in {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
