"""The trial store: every finished trial of a run, one file per trial, under the output folder.

A rerun of the same command takes the trials it finds here and runs only the others,
so a killed run loses at most the trials that were in flight. Each entry is named by
its task key (`dexter_drake.app.trial_task.Task.key`: the scenario's content, mode,
seed, trial index, every option that changes the outcome and the code version), so a
changed option or changed code never finds an old entry: it is recomputed.

Entry format: `<key>.npz` (numpy's zip of arrays, read without pickle): the trial's
arrays, plus `meta`, a JSON text holding the key, the task's description and the
result's non-array values (the physics outcomes). An entry is written to a
temporary file beside it and renamed over its name (`atomic_io.atomic_path`), so a
killed process leaves it whole or absent. It is not fsynced (that cost 20-40 ms per
entry on the shared machine, as much as a sampled trial): after a power cut an entry
may be torn, and a torn entry fails numpy's zip CRC check or the key check, so it counts
as absent and is recomputed, like any entry that cannot be read or holds another key.
Temporary files of killed processes are removed when the store is opened
(`atomic_io.clean_leftovers`, the same rule as for the result folders).

Separate from the run's result folders (summary.json, trials.npz, figures), which
`app/result_folder.py` writes whole from what this store holds.
"""

from __future__ import annotations

import io
import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from dexter_drake.atomic_io import atomic_path, clean_leftovers

#: The store's folder inside an output folder.
FOLDER = "trial_store"
META = "meta"


def encode(key: str, result: dict[str, Any], description: dict[str, Any]) -> bytes:
    """One entry's bytes: `result`'s numpy arrays, and its other (JSON) values in `meta`."""
    arrays = {k: v for k, v in result.items() if isinstance(v, np.ndarray)}
    if META in arrays:
        raise ValueError(f"a result field may not be called {META!r}")
    plain = {k: v for k, v in result.items() if k not in arrays}
    meta = json.dumps({"key": key, "task": description, "values": plain}, sort_keys=True, allow_nan=False)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays, **{META: np.array(meta)})
    return buffer.getvalue()


def decode(data: bytes, key: str) -> dict[str, Any] | None:
    """The result held in an entry's bytes; None if they are not a readable entry for `key`."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            meta = json.loads(str(z[META][()]))
            if not isinstance(meta, dict) or meta.get("key") != key or not isinstance(meta.get("values"), dict):
                return None
            result: dict[str, Any] = {k: z[k] for k in z.files if k != META}
    except Exception:  # noqa: BLE001 - damage of any kind (zip, npy header, JSON) is no entry
        return None
    result.update(meta["values"])
    return result


def round_trip(key: str, result: dict[str, Any], description: dict[str, Any]) -> dict[str, Any]:
    """`result` as the store gives it back, so a run without a store sees the same values."""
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
        try:
            data = self.path(key).read_bytes()
        except OSError:
            return None
        return decode(data, key)

    def put(self, key: str, result: dict[str, Any], description: dict[str, Any]) -> dict[str, Any]:
        """Stores a finished trial atomically; returns it as `get` will return it."""
        data = encode(key, result, description)
        out = decode(data, key)
        assert out is not None
        with atomic_path(self.path(key)) as tmp:
            tmp.write_bytes(data)
        return out

    def keys(self) -> set[str]:
        """The keys of the entries present (not checked)."""
        if not self.folder.is_dir():
            return set()
        return {p.stem for p in self.folder.glob("*.npz") if not p.name.startswith(".")}

    def _remove_leftovers(self) -> int:
        """Removes temporary files of processes no longer running; returns how many."""
        return len(clean_leftovers(self.folder))
