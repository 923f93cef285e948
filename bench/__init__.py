"""Benchmarks: `make bench` (python -m bench.run). Each bench_*.py has `run() -> list[dict]`."""

import os


def pin_one_core() -> None:
    """Runs the calling process on one core, so "one core" figures mean what they say."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[-1]})
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        pass
