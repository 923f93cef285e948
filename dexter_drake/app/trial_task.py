"""One trial as a task: what it is (plain data), the key that fixes its result, and
what a worker does with it.

A `Task` holds a `RunSpec` (scenario content, calibration, exploration program,
model settings, seed, actions: frozen dataclasses of numbers and strings), the
world it runs in (`sampled` or `physics`) and the trial index. Workers build their
own Diagram from it (Drake diagrams do not pickle) and send back plain data: numpy
arrays and, for the robot, a JSON-able dict of outcomes and costs.

The key is the SHA-256 of the task's description and of the code version; the code
version is a hash of everything a trial's result depends on: the library, systems,
diagrams and models (every file), this module, and the versions of Python, drake,
numpy and scipy. A worker whose code version differs from the client's refuses the
task, so a cluster with a stale checkout fails loudly instead of mixing results.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib
import importlib.metadata
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from dexter_drake import step_columns
from dexter_drake.app.run_config import RunSpec
from dexter_drake.atomic_io import scratch_path
from dexter_drake.exploration_loop import run_trial_plain
from dexter_drake.step_columns import ColumnFile

KINDS = ("sampled", "plain", "physics")

#: The packages whose every file is part of the code version.
_CODE_PACKAGES = ("dexter_drake.systems", "dexter_drake.diagrams", "dexter_drake.models")
_VERSIONED = ("drake", "numpy", "scipy")
#: s between a worker's progress reports (a robot action takes longer: each is reported).
STEP_REPORT_INTERVAL = 0.25


@dataclasses.dataclass(frozen=True)
class Task:
    """One trial to run.

    Attributes:
        kind: "sampled" (the sampled world's Drake Diagram), "plain" (the same trial in the
            library's plain loop, equal to the Diagram step for step and several times
            faster: tests/test_exploration_loop.py; it also records the quiescence events)
            or "physics" (the simulated robot).
        spec: everything the trial needs.
        trial: the trial index (a key of every random stream, with the seed).
        record: a physics trial's Meshcat HTML replay goes here (does not change the result).
        scratch: a folder the worker can write and the client read (the trial store's): a
            sampled or plain trial of more than `chunk_rows` actions streams its per-step
            columns into a hidden folder there (`step_columns.StepColumns`) and hands back
            `ColumnFile`s, so its memory is one chunk whatever its length. None: in memory.
            Does not change the result (the runner sets it: `runner.Runner.run`).
        chunk_rows: steps a streaming trial holds in memory (None: this process's
            `step_columns.CHUNK_ROWS`; the runner sends the client's); does not change the result.
        cost: the trial's expected CPU seconds (None: unknown, 0): the runner starts the
            costliest pending tasks first, so parallel workers finish together; does not
            change the result.
    """

    kind: str
    spec: RunSpec
    trial: int
    record: str | None = None
    scratch: str | None = None
    chunk_rows: int | None = None
    cost: float | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"task kind {self.kind!r} is not one of {KINDS}")

    @property
    def actions(self) -> int:
        return self.spec.actions

    def description(self) -> dict[str, Any]:
        """The task as JSON-able data: everything that fixes its result."""
        return {"kind": self.kind, "trial": int(self.trial), "spec": dataclasses.asdict(self.spec)}

    def key(self, code: str | None = None) -> str:
        """SHA-256 (hex) of the description and the code version (default: this process's)."""
        text = json.dumps({"task": self.description(), "code": code or code_version()}, sort_keys=True,
                          separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """SHA-256 (hex) of the code a trial's result depends on (see the module docstring)."""
    h = hashlib.sha256()
    library = Path(importlib.import_module("dexter_drake").__file__).parent
    files = [(f"dexter_drake/{p.name}", p) for p in sorted(library.glob("*.py"))]
    for name in _CODE_PACKAGES:
        root = Path(importlib.import_module(name).__file__).parent
        files += [(f"{name}/{p.relative_to(root).as_posix()}", p) for p in sorted(root.rglob("*"))
                  if p.is_file() and "__pycache__" not in p.parts]
    files.append((f"dexter_drake.app/{Path(__file__).name}", Path(__file__)))
    for label, path in files:
        h.update(f"{label}\0".encode())
        h.update(path.read_bytes())
        h.update(b"\0")
    h.update(f"python {sys.version_info[0]}.{sys.version_info[1]}\0".encode())
    for dist in _VERSIONED:
        h.update(f"{dist} {importlib.metadata.version(dist)}\0".encode())
    return h.hexdigest()


def run_task(task: Task, code: str | None = None, on_step: Callable[[int], None] | None = None) -> dict:
    """Worker: runs one trial; plain data back.

    Args:
        task: the trial.
        code: the client's code version; a different local one raises RuntimeError.
        on_step: called with the number of actions done, after an action (progress): after
            every robot action, at most every STEP_REPORT_INTERVAL s in the sampled world.
    """
    if code is not None and code != code_version():
        raise RuntimeError(f"this worker's code version {code_version()[:12]} is not the client's "
                           f"{code[:12]}: install the same commit and pinned packages on every worker")
    report = _every(on_step, task.actions) if on_step else None
    if task.kind == "sampled":
        return _sampled(task, report)
    if task.kind == "plain":
        return _plain(task)
    return _physics(task, report)


def _every(on_step: Callable[[int], None], actions: int, interval: float = STEP_REPORT_INTERVAL):
    """An on_action hook passing (step) to `on_step` at most every `interval` s, and the last step."""
    last = [-float("inf")]

    def hook(step: int, record=None) -> None:
        now = time.perf_counter()
        if step >= actions or now - last[0] >= interval:
            last[0] = now
            on_step(int(step))

    return hook


def columns_folder(task: Task) -> str | None:
    """Where the trial streams its per-step columns: a new hidden folder in `task.scratch`
    (named so that `atomic_io.clean_leftovers` removes it once this process is gone) for a
    trial longer than `task.chunk_rows` actions; None (in memory) otherwise."""
    if task.scratch is None or task.actions <= (task.chunk_rows or step_columns.CHUNK_ROWS):
        return None
    return str(scratch_path(Path(task.scratch) / "columns", f"trial{int(task.trial)}"))


def _sampled(task: Task, on_action) -> dict[str, np.ndarray]:
    from dexter_drake.diagrams.sampled_exploration import run_trial

    s = task.spec
    r = run_trial(s.scenario, s.calibration, s.config, s.model_config, s.seed, task.trial, s.actions,
                  on_action=on_action, columns_folder=columns_folder(task), chunk_rows=task.chunk_rows)
    return _arrays(r)


def _plain(task: Task) -> dict[str, np.ndarray]:
    s = task.spec
    return run_trial_plain(s.scenario, s.calibration, s.config, s.model_config, s.seed, task.trial, s.actions,
                           columns_folder=columns_folder(task), chunk_rows=task.chunk_rows)


def _arrays(r) -> dict[str, np.ndarray]:
    """A TrialResult's per-trial arrays (all its fields but the models; streamed columns
    stay `ColumnFile`s), and each final model's count of rejected (non-finite) updates."""
    out = {f.name: v if isinstance(v := getattr(r, f.name), ColumnFile) else np.asarray(v)
           for f in dataclasses.fields(r) if f.name != "models"}
    out["rejected_updates"] = np.array([m.rejected_updates for m in r.models], np.int64)
    return out


def _physics(task: Task, on_action) -> dict:
    from dexter_drake.diagrams.exploration import run_physics_trial

    s = task.spec
    t = run_physics_trial(s.scenario, s.calibration, s.config, s.model_config, s.seed, task.trial, s.actions,
                          record=task.record, on_action=on_action)
    out: dict[str, Any] = _arrays(t.result)
    out["physics"] = {
        "trial": int(task.trial), "wall_s": float(t.wall_s), "sim_s": float(t.sim_s),
        "policy_source": t.policy_source,
        "action_sim_s": [float(x) for x in t.action_sim_s],
        "outcomes": [{"request_id": int(o.request_id), "action": int(o.action), "success": bool(o.success),
                      "features": [float(x) for x in o.features], "defined": [bool(d) for d in o.defined],
                      "context": [[float(x) if np.isfinite(x) else None for x in row] for row in o.context]}
                     for o in t.outcomes],
        "records": [[rec.behaviour, bool(rec.success), [float(x) for x in rec.features]]
                    for rec in t.records],
    }
    return out


def warm_up() -> None:
    """Imports the sampled world's Diagram code (a fresh worker's first trial is then not slower)."""
    importlib.import_module("dexter_drake.diagrams.sampled_exploration")
