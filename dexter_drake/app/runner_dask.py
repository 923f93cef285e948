"""The `dask` executor: trials as Dask distributed tasks (the optional extra `[cluster]`).

Imported only by `runner.make_executor` when `--executor dask` is asked for, so the
core never imports dask. Each task is `trial_task.run_task` on a `Task` (plain,
picklable data); the worker builds its own Diagrams and sends back plain arrays.
Robot trials report each action as a Dask event on a topic of this run
(`Worker.log_event`), which the client passes to the progress display. With no
scheduler address, a LocalCluster on 127.0.0.1 with `jobs` worker processes of one
thread each (no dashboard, no memory limit: a robot trial's memory is what it is,
and a nanny restarting a worker would only lose the trial). See docs/scaling.md.
"""

from __future__ import annotations

import logging
import os
from typing import Sequence

from distributed import Client, LocalCluster, as_completed, get_worker

from dexter_drake.app.trial_task import Task, run_task


def _dask_task(task: Task, code: str, topic: str, j: int) -> dict:
    """Worker: runs one trial, logging each robot action on `topic` as [j, actions done]."""
    worker = get_worker()
    return run_task(task, code, lambda k: worker.log_event(topic, [j, int(k)]))


class DaskExecutor:
    """Runs tasks on a Dask scheduler (at `scheduler`, else a LocalCluster of `jobs` workers)."""

    def __init__(self, scheduler: str | None = None, jobs: int = 1):
        self.shares_files = scheduler is None  # a LocalCluster's workers are on this machine
        self.cluster = None
        if scheduler is None:
            self.cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                                        dashboard_address=None, memory_limit=0, silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        else:
            self.client = Client(scheduler)

    def run(self, tasks: Sequence[Task], code: str, on_step, on_done) -> None:
        topic = f"dexter-drake-progress-{os.urandom(8).hex()}"
        self.client.subscribe_topic(topic, lambda event: on_step(int(event[1][0]), int(event[1][1])))
        try:
            futures = [self.client.submit(_dask_task, task, code, topic, j, pure=False,
                                          key=f"dexter-drake-trial-{task.key(code)[:20]}-{j}")
                       for j, task in enumerate(tasks)]
            position = {f.key: j for j, f in enumerate(futures)}
            for future, result in as_completed(futures, with_results=True):
                on_done(position[future.key], result)
                future.release()
        finally:
            self.client.unsubscribe_topic(topic)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()
