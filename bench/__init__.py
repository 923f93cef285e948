"""Benchmarks: `make bench` (python -m bench.run). Each bench_*.py has `run() -> list[dict]`."""
