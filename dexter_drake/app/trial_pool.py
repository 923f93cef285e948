"""Trials in a process pool: spawn workers, each building its own Diagram; results come
back as plain arrays in trial order, so `--jobs 1` and `--jobs N` give the same bytes."""

from __future__ import annotations

import contextlib
import multiprocessing
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from dexter_drake.app.run_config import RunSpec
from dexter_drake.step_columns import IN_MEMORY_ACTIONS


def columns_folder(steps_folder: str | None, trial: int, actions: int) -> str | None:
    """Where a trial streams its per-step columns: under `steps_folder` when it has more than
    `step_columns.IN_MEMORY_ACTIONS` actions, else None (in memory)."""
    if steps_folder is None or actions <= IN_MEMORY_ACTIONS:
        return None
    return str(Path(steps_folder) / f"trial-{trial:06d}")


def sampled_trial(args: tuple) -> dict[str, np.ndarray]:
    """Worker: one trial in the Drake Diagram; plain arrays back (`(spec, trial)`), or for a
    long trial with `(spec, trial, steps_folder)` its per-step columns as files there."""
    spec, trial, steps_folder = (*args, None)[:3]
    from dexter_drake.diagrams.sampled_exploration import run_trial

    r = run_trial(spec.scenario, spec.calibration, spec.config, spec.model_config, spec.seed, trial,
                  spec.actions, columns_folder(steps_folder, trial, spec.actions))
    return {"action": r.action, "success": r.success, "reward": r.reward, "change": r.change,
            "predicates": r.predicates, "first_quiescence_execution": r.first_quiescence_execution,
            "first_quiescence_step": r.first_quiescence_step,
            "settled_quiescence_execution": r.settled_quiescence_execution, "executions": r.executions,
            "rejected_updates": np.array([m.rejected_updates for m in r.models], np.int64)}


class ProgressBar:
    """A minimal text progress bar on a stream (stderr), drawn by hand."""

    def __init__(self, total: int, label: str, stream=None, width: int = 30):
        self.total, self.label, self.width = max(total, 1), label, width
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self.start = time.perf_counter()
        self._draw()

    def _draw(self):
        frac = self.done / self.total
        fill = int(round(frac * self.width))
        elapsed = time.perf_counter() - self.start
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (self.width - fill)}] "
                          f"{self.done}/{self.total} {elapsed:5.1f}s")
        self.stream.flush()

    def update(self, n: int = 1):
        self.done += n
        self._draw()

    def close(self):
        self.stream.write("\n")
        self.stream.flush()


def _warm_up(_: int) -> int:
    """Imports the Diagram code in a fresh worker (so the first trial is not slower)."""
    import dexter_drake.diagrams.sampled_exploration  # noqa: F401

    return 0


@contextlib.contextmanager
def worker_pool(jobs: int) -> Iterator[Any]:
    """A spawn process pool of `jobs` warmed-up workers (None for jobs <= 1), to reuse across runs."""
    if jobs <= 1:
        yield None
        return
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(processes=jobs) as pool:
        pool.map(_warm_up, range(jobs))
        yield pool


def run_trials(spec: RunSpec, trials: int, jobs: int = 1, progress: Callable[[], None] | None = None,
               pool: Any = None, steps_folder: str | None = None) -> list[dict[str, np.ndarray]]:
    """Runs trials 0..trials-1, serially or in spawned processes; results in trial order.

    Args:
        pool: a `worker_pool` to use (else one is made when `jobs` > 1).
        steps_folder: a scratch folder where long trials stream their per-step columns
            (`columns_folder`); the caller removes it once the results are written.
    """
    if pool is None and jobs > 1 and trials > 1:
        with worker_pool(min(jobs, trials)) as own:
            return run_trials(spec, trials, jobs, progress, own, steps_folder)
    tasks = ((spec, t, steps_folder) for t in range(trials))  # lazily: nothing is built per trial before it runs
    results = []
    if pool is None:
        for task in tasks:
            results.append(sampled_trial(task))
            if progress:
                progress()
        return results
    for r in pool.imap(sampled_trial, tasks, chunksize=1):
        results.append(r)
        if progress:
            progress()
    return results
