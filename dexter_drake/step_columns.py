"""A trial's per-step record as columns, filled as the trial runs: in memory, or streamed to disk.

Keeping every `exploration.StepRecord` object costs about 1.4 kB per action (an
object, a tuple and a small array each); the summary and `trials.npz` need only
five numbers per step and model. `StepColumns` holds exactly those: 17 + 16 n
bytes per action for n models (65 B for the paper's three behaviours),
allocated once. Given a `folder` (`run_trial`'s `columns_folder`), it holds only
`CHUNK_ROWS` steps in memory and appends each full chunk to one raw file per
column; `arrays()` then returns `ColumnFile`s, which read a slice of rows at a
time, so nothing of the trial's length stays in memory in the process that ran
it nor in the one that reads it. A run streams every trial longer than a chunk
(`trial_task.Task.scratch`); the trial store copies the files into its entry and
gives them back as `ColumnFile`s at their offsets in it (docs/reliability.md,
"Bounded runs").
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

#: Steps buffered in memory by a disk-backed StepColumns before they are appended to its files.
CHUNK_ROWS = 4096
#: The columns: name -> (dtype, per-model?).
COLUMNS = {"action": (np.int64, False), "success": (np.bool_, False), "reward": (np.float64, False),
           "change": (np.float64, True), "predicates": (np.int64, True)}


class ColumnFile:
    """One column of a trial in a raw C-order file: (rows,) or (rows, width) of `dtype`,
    from byte `offset` on.

    Slicing rows (`c[a:b]`) reads just those rows; `numpy.asarray(c)` reads all of
    it. Pickles as its path, so a worker process can hand it to the parent.
    """

    def __init__(self, path: str | os.PathLike, dtype, shape: tuple[int, ...], offset: int = 0):
        self.path, self.dtype, self.shape = str(path), np.dtype(dtype), tuple(int(s) for s in shape)
        self.offset = int(offset)  # bytes before row 0 (a member of an uncompressed .npz)

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key) -> np.ndarray:
        if not isinstance(key, slice) or key.step not in (None, 1):
            raise TypeError("ColumnFile: only row slices a:b can be read")
        start, stop, _ = key.indices(self.shape[0])
        stop = max(start, stop)
        width = int(np.prod(self.shape[1:], dtype=np.int64))
        data = np.fromfile(self.path, self.dtype, count=(stop - start) * width,
                           offset=self.offset + start * width * self.dtype.itemsize)
        return data.reshape((stop - start,) + self.shape[1:])

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        whole = self[:]
        return whole if dtype is None else whole.astype(dtype)


class StepColumns:
    """Per-step arrays of one trial of `actions` actions and `n` models.

    Attributes:
        action, success, reward: (actions,) per step (with a folder: the current chunk),
            filled a batch of steps at a time: read them through `arrays()`.
        change, predicates: (actions, n) per step and model (likewise).
        count: steps recorded so far.
        last_step: the `step` of the latest record (-1: none).
        folder: where the columns' files are (None: in memory).
        chunk_rows: steps held in memory with a folder (default CHUNK_ROWS).
    """

    def __init__(self, actions: int, n: int, folder: str | os.PathLike | None = None,
                 chunk_rows: int | None = None):
        self.actions, self.n = actions, n
        self.folder = None if folder is None else Path(folder)
        self._batch = min(actions, chunk_rows or CHUNK_ROWS)  # steps kept as Python values at most
        rows = actions if self.folder is None else self._batch
        for name, (dtype, per_model) in COLUMNS.items():
            setattr(self, name, np.zeros((rows, n) if per_model else rows, dtype))
        self.count = 0
        self.last_step = -1
        self._settled = 0  # steps in the arrays (or the files)
        self._flushed = 0  # steps in the files
        # Steps not yet in the arrays, one list per column: a list append costs half
        # a numpy element store, and a batch is stored at once (the same values).
        self._pending: tuple[list, ...] = tuple([] for _ in COLUMNS)
        if self.folder is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
            for name in COLUMNS:
                open(self._path(name), "wb").close()

    def _path(self, name: str) -> Path:
        return self.folder / f"{name}.bin"

    def __len__(self) -> int:
        return self.count

    def append(self, record) -> None:
        """Stores a `StepRecord` (step, action, success, reward, change, predicates)."""
        k = self.count
        if k >= self.actions:
            raise IndexError(f"StepColumns: more than {self.actions} steps")
        action, success, reward, change, predicates = self._pending
        action.append(record.action)
        success.append(record.success)
        reward.append(record.reward)
        change.append(record.change)
        predicates.append(record.predicates)
        self.count = k + 1
        self.last_step = record.step
        if len(action) == self._batch:
            self._settle()

    def _settle(self) -> None:
        """Moves the pending steps into the arrays; with a folder, appends them to the files."""
        m = len(self._pending[0])
        start = self._settled - self._flushed
        for name, values in zip(COLUMNS, self._pending):
            if m:
                getattr(self, name)[start:start + m] = values
            values.clear()
        self._settled += m
        if self.folder is not None:
            rows = self._settled - self._flushed
            for name in COLUMNS:
                with open(self._path(name), "ab") as f:
                    f.write(np.ascontiguousarray(getattr(self, name)[:rows]).tobytes())
            self._flushed = self._settled

    def arrays(self) -> dict[str, np.ndarray | ColumnFile]:
        """The filled part of each column: views (in memory), or `ColumnFile`s (on disk)."""
        k = self.count
        self._settle()
        if self.folder is None:
            return {name: getattr(self, name)[:k] for name in COLUMNS}
        return {name: ColumnFile(self._path(name), dtype, (k, self.n) if per_model else (k,))
                for name, (dtype, per_model) in COLUMNS.items()}


def discard(result: dict) -> None:
    """Removes the files StepColumns wrote behind `result`'s `ColumnFile`s (`<column>.bin`),
    and their folder once empty: a trial's streamed columns, after the trial store has
    copied them into its entry. Any other file (a store entry's) is left alone."""
    folders = set()
    for value in result.values():
        if isinstance(value, ColumnFile) and Path(value.path).name in {f"{c}.bin" for c in COLUMNS}:
            Path(value.path).unlink(missing_ok=True)
            folders.add(Path(value.path).parent)
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:  # not empty (another column's file, not ours) or gone
            pass
