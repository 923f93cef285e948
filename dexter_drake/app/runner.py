"""The trial runner: every multi-trial command runs its trials here.

    from dexter_drake.app.runner import Runner, RunnerOptions
    from dexter_drake.app.trial_task import Task

    tasks = [Task("sampled", prepared.spec, t) for t in range(25)]
    with Runner(RunnerOptions(executor="local", jobs=2), out="out") as runner:
        results = runner.run(tasks, label="three-objects")   # in task order

`results[i]` is task i's plain data (numpy arrays; a robot trial also has a
"physics" dict), the same values whichever executor and however many workers ran
it, and the same whether it was computed now or taken from the trial store: a
result always passes through the store's encoding (`trial_store.round_trip`).

Executors (`RunnerOptions.executor`):

* `local`: in this process with `jobs` 1, else a spawn process pool of `jobs`
  workers, each building its own Diagrams;
* `dask`: Dask distributed (the optional extra `[cluster]`; `runner_dask.py`): the
  scheduler at `scheduler`, or a LocalCluster on 127.0.0.1 with `jobs` worker
  processes of one thread each.

With an output folder, each finished trial goes to its trial store
(`OUT/trial_store/`, `trial_store.py`) before the next result is taken, and tasks
already there are not run again (unless `fresh`). A trial longer than
`step_columns.CHUNK_ROWS` actions streams its per-step columns into the store's
folder (`Task.scratch`; without an output folder, into a temporary store the runner
removes when it closes), the store copies them into the trial's entry and hands them
back as `ColumnFile`s read a chunk at a time: memory stays flat with the number of
actions (docs/reliability.md, "Bounded runs"). Results holding `ColumnFile`s are
readable while their store exists (a temporary store: until the runner closes).
Robot trials report each action to the one progress display (`progress.py`), from
pool and cluster workers too.

Commands add the runner's options with `add_arguments(parser)` and read them with
`options_from_args(args)`.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import multiprocessing
import os
import queue as queue_module
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, Protocol, Sequence

from dexter_drake import step_columns
from dexter_drake.app.progress import Progress
from dexter_drake.app.trial_store import TrialStore, round_trip
from dexter_drake.app.trial_task import Task, code_version, run_task, warm_up
from dexter_drake.errors import ConfigError

EXECUTORS = ("local", "dask")

#: Called with (task position, actions done) / (task position, result).
OnStep = Callable[[int, int], None]
OnDone = Callable[[int, dict], None]


@dataclasses.dataclass(frozen=True)
class RunnerOptions:
    """How trials run; none of these changes a result.

    Attributes:
        executor: "local" or "dask".
        jobs: worker processes (local pool, or the LocalCluster's workers).
        scheduler: a Dask scheduler's address (dask only; None: a LocalCluster).
        fresh: ignore the trial store's entries (finished trials are still stored).
        quiet: no progress display.
    """

    executor: str = "local"
    jobs: int = 1
    scheduler: str | None = None
    fresh: bool = False
    quiet: bool = False

    def check(self) -> None:
        """ConfigError naming the option unless the options make sense."""
        if self.executor not in EXECUTORS:
            raise ConfigError("--executor", "executor", f"unknown {self.executor!r}; known: {', '.join(EXECUTORS)}")
        if self.jobs < 1:
            raise ConfigError("--jobs", "jobs", f"must be >= 1, got {self.jobs}")
        if self.scheduler is not None and self.executor != "dask":
            raise ConfigError("--scheduler", "scheduler", "needs --executor dask")


class Executor(Protocol):
    """Runs tasks somewhere; reports each robot action and each result as it arrives.
    `shares_files`: its workers write files the client can read (long trials then stream)."""

    shares_files: bool

    def run(self, tasks: Sequence[Task], code: str, on_step: OnStep, on_done: OnDone) -> None: ...

    def close(self) -> None: ...


class LocalExecutor:
    """In this process (`jobs` 1), or a spawn pool of `jobs` workers kept for the runner's life."""

    shares_files = True  # the workers' files are this machine's

    def __init__(self, jobs: int = 1):
        self.jobs = jobs
        self._pool = None
        self._steps = None

    def run(self, tasks: Sequence[Task], code: str, on_step: OnStep, on_done: OnDone) -> None:
        if self.jobs <= 1 or len(tasks) <= 1 and self._pool is None:
            for j, task in enumerate(tasks):
                on_done(j, run_task(task, code, lambda k, j=j: on_step(j, k)))
            return
        pool = self._ensure_pool()
        run_id = os.urandom(8).hex()
        stop = threading.Event()
        relay = threading.Thread(target=self._relay_steps, args=(run_id, on_step, stop), daemon=True)
        relay.start()
        try:
            physics = any(t.kind == "physics" for t in tasks)
            chunk = 1 if physics else max(1, min(8, len(tasks) // (4 * self.jobs)))
            work = [(run_id, j, task, code) for j, task in enumerate(tasks)]
            for j, result in pool.imap_unordered(_pool_task, work, chunksize=chunk):
                on_done(j, result)
        finally:
            stop.set()
            relay.join()

    def _ensure_pool(self):
        if self._pool is None:
            ctx = multiprocessing.get_context("spawn")
            self._steps = ctx.Queue()
            self._pool = ctx.Pool(processes=self.jobs, initializer=_pool_init, initargs=(self._steps, os.getpid()))
        return self._pool

    def _relay_steps(self, run_id: str, on_step: OnStep, stop: threading.Event) -> None:
        """Passes the workers' per-action reports of run `run_id` to `on_step` (a thread)."""
        while not stop.is_set():
            try:
                rid, j, k = self._steps.get(timeout=0.2)
            except queue_module.Empty:
                continue
            except (EOFError, OSError):
                return
            if rid == run_id:
                on_step(j, k)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None


_STEPS = None  # a pool worker's queue of per-action reports


def _pool_init(steps, parent: int) -> None:
    global _STEPS
    _STEPS = steps
    threading.Thread(target=_exit_with, args=(parent,), daemon=True).start()
    warm_up()


def _exit_with(parent: int, period: float = 1.0) -> None:
    """Ends this pool worker once its parent has gone (killed with SIGKILL, say), instead
    of computing a trial nobody will store."""
    while True:
        time.sleep(period)
        if os.getppid() != parent:
            os._exit(1)


def _pool_task(work: tuple[str, int, Task, str]) -> tuple[int, dict]:
    run_id, j, task, code = work
    return j, run_task(task, code, lambda k: _STEPS.put((run_id, j, k)))


def make_executor(options: RunnerOptions) -> Executor:
    """The executor `options` name (ConfigError when the dask extra is not installed)."""
    if options.executor == "local":
        return LocalExecutor(options.jobs)
    try:
        # The optional extra is imported only when asked for: the core never imports dask.
        dask_runner = importlib.import_module("dexter_drake.app.runner_dask")
    except ImportError as e:
        raise ConfigError("--executor", "executor", f"dask needs the optional extra [cluster] "
                          f"(pip install -e \".[cluster]\"): {e}") from None
    return dask_runner.DaskExecutor(options.scheduler, options.jobs)


@dataclasses.dataclass
class RunStats:
    """What one `Runner.run` did."""

    tasks: int = 0
    stored: int = 0  # taken from the trial store
    computed: int = 0


class Runner:
    """Runs lists of tasks with one executor (started when first needed) and one trial store.

    Args:
        options: executor, jobs, scheduler, fresh, quiet.
        out: the output folder whose trial store is used (None: no store).
        stream: where the progress display goes (default stderr).
    """

    def __init__(self, options: RunnerOptions = RunnerOptions(), out: str | os.PathLike | None = None,
                 stream=None):
        options.check()
        self.options = options
        self.store = TrialStore.under(out) if out is not None else None
        self.stream = stream if stream is not None else sys.stderr
        self.code = code_version()
        self.stats: list[RunStats] = []
        self._executor: Executor | None = None
        self._temporary: TrialStore | None = None  # a temporary trial store (no `out`)

    def __enter__(self) -> "Runner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._executor is not None:
            self._executor.close()
            self._executor = None
        if self._temporary is not None:
            shutil.rmtree(self._temporary.folder, ignore_errors=True)
            self._temporary = None

    def _store_for(self, task: Task) -> TrialStore | None:
        """Where task's result goes: the output folder's store; without one, a temporary
        store for a trial that streams (longer than CHUNK_ROWS), None (in memory) otherwise."""
        if self.store is not None or task.actions <= step_columns.CHUNK_ROWS:
            return self.store
        if self._temporary is None:
            self._temporary = TrialStore(tempfile.mkdtemp(prefix="dexter-drake-trials-"))
        return self._temporary

    def _streaming(self, task: Task) -> Task:
        """`task` as a worker runs it: streaming its columns into its store's folder when
        the executor's workers share this machine's files (`Task.scratch`)."""
        store = self._store_for(task)
        if store is None or not self.executor().shares_files:
            return task
        return dataclasses.replace(task, scratch=str(store.folder.absolute()),
                                   chunk_rows=step_columns.CHUNK_ROWS)

    def executor(self) -> Executor:
        if self._executor is None:
            self._executor = make_executor(self.options)
        return self._executor

    def run(self, tasks: Sequence[Task], label: str = "trials") -> list[dict[str, Any]]:
        """Runs `tasks` (or takes them from the store), costliest first (`Task.cost`);
        their results in task order."""
        if not tasks:
            return []
        keys = [t.key(self.code) for t in tasks]
        results: list[dict | None] = [None] * len(tasks)
        if self.store is not None and not self.options.fresh:
            for i, (task, key) in enumerate(zip(tasks, keys)):
                if task.record is None or Path(task.record).exists():
                    results[i] = self.store.get(key)
        # Costliest first (longest-processing-time order; ties keep task order): with
        # several workers the last to finish then starts early. Results stay in task order.
        pending = sorted((i for i, r in enumerate(results) if r is None), key=lambda i: -(tasks[i].cost or 0.0))
        stats = RunStats(len(tasks), len(tasks) - len(pending), len(pending))
        self.stats.append(stats)
        stored = {i for i, r in enumerate(results) if r is not None}
        bar = Progress([t.actions for t in tasks], label, stored, self.stream, enabled=not self.options.quiet)

        def on_step(j: int, k: int) -> None:
            bar.step(pending[j], k)

        def on_done(j: int, result: dict) -> None:
            i = pending[j]
            description = tasks[i].description()
            store = self._store_for(tasks[i])
            if store is not None:
                results[i] = store.put(keys[i], result, description)
            else:
                results[i] = round_trip(keys[i], result, description)
            step_columns.discard(result)  # the streamed columns, now in the entry
            bar.done(i)

        try:
            if pending:
                self.executor().run([self._streaming(tasks[i]) for i in pending], self.code, on_step, on_done)
        finally:
            bar.close()
        missing = [i for i, r in enumerate(results) if r is None]
        if missing:
            raise RuntimeError(f"the executor returned no result for tasks {missing}")
        return results  # type: ignore[return-value]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds --jobs, --force, --executor, --scheduler, --fresh and --quiet to a command's parser."""
    parser.add_argument("--jobs", type=int, default=1,
                        help="worker processes: the local pool's, or the LocalCluster's with --executor dask "
                        "(default 1; at most the usable cores unless --force)")
    parser.add_argument("--force", action="store_true", help="allow --jobs above the usable cores")
    parser.add_argument("--executor", default="local", choices=EXECUTORS,
                        help="where trials run: local (this machine's process pool) or dask (Dask "
                        "distributed, the optional extra [cluster]; see docs/scaling.md) (default local)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="a Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a LocalCluster on "
                        "127.0.0.1 with --jobs workers)")
    parser.add_argument("--fresh", action="store_true",
                        help="recompute every trial, ignoring the trial store in the output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress display")


def options_from_args(args: argparse.Namespace) -> RunnerOptions:
    """The runner options given on a command line parsed with `add_arguments`."""
    options = RunnerOptions(executor=args.executor, jobs=args.jobs, scheduler=args.scheduler,
                            fresh=args.fresh, quiet=args.quiet)
    options.check()
    return options
