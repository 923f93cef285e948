"""The trial store: every finished trial of a run, one file per trial, under the output folder.

A rerun of the same command takes the trials it finds here and runs only the others,
so a killed run loses at most the trials that were in flight. Each entry is named by
its task key (`dexter_drake.app.trial_task.Task.key`: the scenario's content, mode,
seed, trial index, every option that changes the outcome and the code version), so a
changed option or changed code never finds an old entry: it is recomputed.

Entry format: `<key>.npz` (numpy's zip of .npy members, read without pickle): the
trial's arrays, plus `meta`, a JSON text holding the key, the task's description and
the result's non-array values (the physics outcomes). Members of at most
`step_columns.CHUNK_ROWS` rows are compressed and read back whole; longer ones (the
per-step columns of a long trial) are stored uncompressed, written from the trial's
column files a chunk at a time (`npz_stream.write_npz_stream`) and given back as
`step_columns.ColumnFile`s at their offsets in the entry, so neither writing nor
reading an entry holds a whole long column in memory. An entry is written to a
temporary file beside it and renamed over its name (`atomic_io.atomic_path`), so a
killed process leaves it whole or absent. It is not fsynced (that cost 20-40 ms per
entry on the shared machine, as much as a sampled trial): after a power cut an entry
may be torn, and a torn entry fails numpy's zip CRC check (every member is read once,
a MiB at a time, when the entry is read) or the key check, so it counts as absent and
is recomputed, like any entry that cannot be read or holds another key. Temporary
files of killed processes, and the column files of trials they were streaming (hidden
folders in the store, `trial_task.Task.scratch`), are removed when the store is opened
(`atomic_io.clean_leftovers`, the same rule as for the result folders).

Separate from the run's result folders (summary.json, trials.npz, figures), which
`app/result_folder.py` writes whole from what this store holds.
"""

from __future__ import annotations

import io
import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from numpy.lib import format as npy_format

from dexter_drake import step_columns
from dexter_drake.atomic_io import atomic_path, clean_leftovers
from dexter_drake.npz_stream import stored_members, write_npz_stream
from dexter_drake.step_columns import ColumnFile

#: The store's folder inside an output folder.
FOLDER = "trial_store"
META = "meta"


def write_entry(file, key: str, result: Mapping[str, Any], description: dict[str, Any]) -> None:
    """Writes one entry to `file` (a path or a binary file object): `result`'s arrays (numpy
    arrays or `ColumnFile`s, copied a chunk at a time) and its other (JSON) values in `meta`."""
    arrays = {k: v for k, v in result.items() if isinstance(v, (np.ndarray, ColumnFile))}
    if META in arrays:
        raise ValueError(f"a result field may not be called {META!r}")
    plain = {k: v for k, v in result.items() if k not in arrays}
    meta = json.dumps({"key": key, "task": description, "values": plain}, sort_keys=True, allow_nan=False)
    write_npz_stream(file, {**arrays, META: np.array(meta)}, stored_above=step_columns.CHUNK_ROWS)


def read_entry(path: str | os.PathLike, key: str) -> dict[str, Any] | None:
    """The result held in the entry at `path` (long members as `ColumnFile`s into it);
    None if it is not a whole, readable entry for `key`."""
    try:
        with zipfile.ZipFile(path) as z:
            for name in z.namelist():  # the CRC of every member, a MiB at a time: a torn entry is none
                with z.open(name) as f:
                    while f.read(1 << 20):
                        pass
            with z.open(META + ".npy") as f:
                meta = json.loads(str(npy_format.read_array(f, allow_pickle=False)[()]))
            if not isinstance(meta, dict) or meta.get("key") != key or not isinstance(meta.get("values"), dict):
                return None
            in_place = stored_members(path) if not isinstance(path, io.BytesIO) else {}
            result: dict[str, Any] = {}
            for member in z.namelist():
                name = member[:-4] if member.endswith(".npy") else member
                if name == META:
                    continue
                if name in in_place:
                    offset, dtype, shape = in_place[name]
                    result[name] = ColumnFile(path, dtype, shape, offset)
                else:
                    with z.open(member) as f:
                        result[name] = npy_format.read_array(f, allow_pickle=False)
    except Exception:  # noqa: BLE001 - damage of any kind (zip, npy header, JSON) is no entry
        return None
    result.update(meta["values"])
    return result


def encode(key: str, result: Mapping[str, Any], description: dict[str, Any]) -> bytes:
    """One entry's bytes (`write_entry`)."""
    buffer = io.BytesIO()
    write_entry(buffer, key, result, description)
    return buffer.getvalue()


def decode(data: bytes, key: str) -> dict[str, Any] | None:
    """The result held in an entry's bytes, every array in memory; None if they are not a
    readable entry for `key`."""
    return read_entry(io.BytesIO(data), key)


def round_trip(key: str, result: Mapping[str, Any], description: dict[str, Any]) -> dict[str, Any]:
    """`result` as the store gives it back, so a run without a store sees the same values
    (in memory: for trials that do not stream, `step_columns.CHUNK_ROWS` actions at most)."""
    out = decode(encode(key, result, description), key)
    assert out is not None
    return out


class TrialStore:
    """Finished trials keyed by task key, in `folder` (created on the first write)."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        self.removed_leftovers = self._remove_leftovers()

    @classmethod
    def under(cls, out: str | os.PathLike) -> "TrialStore":
        """The store of output folder `out`."""
        return cls(Path(out) / FOLDER)

    def path(self, key: str) -> Path:
        if not re.fullmatch(r"[0-9a-f]{16,128}", key):
            raise ValueError(f"not a task key: {key!r}")
        return self.folder / f"{key}.npz"

    def get(self, key: str) -> dict[str, Any] | None:
        """The stored result of task `key` (None: absent, unreadable or of another key)."""
        path = self.path(key)
        return read_entry(path, key) if path.is_file() else None

    def put(self, key: str, result: Mapping[str, Any], description: dict[str, Any]) -> dict[str, Any]:
        """Stores a finished trial atomically; returns it as `get` returns it (read back)."""
        with atomic_path(self.path(key)) as tmp:
            write_entry(tmp, key, result, description)
        out = self.get(key)
        if out is None:
            raise RuntimeError(f"trial store: the entry {self.path(key)} just written cannot be read back")
        return out

    def keys(self) -> set[str]:
        """The keys of the entries present (not checked)."""
        if not self.folder.is_dir():
            return set()
        return {p.stem for p in self.folder.glob("*.npz") if not p.name.startswith(".")}

    def _remove_leftovers(self) -> int:
        """Removes temporary files of processes no longer running; returns how many."""
        return len(clean_leftovers(self.folder))
