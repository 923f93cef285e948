"""A compressed .npz written member by member and chunk by chunk, never whole in memory.

`write_npz_stream(path, members)` gives the same archive as
`numpy.savez_compressed(path, **{k: numpy.stack(v)})` (the same .npy members, the
same deflate stream), but a member given as a sequence of per-trial arrays is
written trial by trial, `CHUNK_BYTES` at a time, so the stacked array is never
built: memory stays at one chunk whatever the run's length. Each zip entry carries
the fixed timestamp numpy's writer gives it (`ZIP_TIME`), so equal arrays give equal
bytes, and the archive is byte for byte numpy's (`tests/test_memory.py` checks it).
"""

from __future__ import annotations

import os
import zipfile
from typing import Mapping, Sequence

import numpy as np
from numpy.lib import format as npy_format

#: The timestamp of every entry (the zip format's earliest): bytes depend only on the data.
ZIP_TIME = (1980, 1, 1, 0, 0, 0)
#: Bytes of array data handed to the compressor at a time.
CHUNK_BYTES = 1 << 22


def _header(shape: tuple[int, ...], dtype: np.dtype) -> dict:
    return {"descr": npy_format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape}


def _write_rows(f, array: np.ndarray, dtype: np.dtype) -> None:
    """The C-order bytes of `array` (as `dtype`), a chunk of rows at a time."""
    rows = max(1, CHUNK_BYTES // max(1, dtype.itemsize * int(np.prod(array.shape[1:], dtype=np.int64))))
    for start in range(0, max(len(array), 0), rows):
        f.write(np.ascontiguousarray(array[start:start + rows], dtype=dtype).tobytes())


def write_npz_stream(path: str | os.PathLike, members: Mapping[str, np.ndarray | Sequence[np.ndarray]]) -> None:
    """Writes a compressed .npz at `path` (not atomically: a scratch file the caller moves).

    Args:
        members: name -> an array (written as it is), or a list of equally shaped
            arrays (written as their stack along a new first axis, one at a time).
    """
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
        for key, value in members.items():
            # parts: numpy arrays, or anything with shape, dtype and row slices (step_columns.ColumnFile)
            parts = [value] if isinstance(value, np.ndarray) else [
                v if hasattr(v, "shape") and hasattr(v, "dtype") else np.asanyarray(v) for v in value]
            if not parts:
                raise ValueError(f"write_npz_stream: member {key!r} has no arrays")
            if isinstance(value, np.ndarray):
                shape, dtype = value.shape, value.dtype
            else:
                shape, dtype = (len(parts),) + tuple(parts[0].shape), np.result_type(*(p.dtype for p in parts))
                if any(p.shape != parts[0].shape for p in parts):
                    raise ValueError(f"write_npz_stream: member {key!r} has arrays of different shapes")
            if dtype.hasobject:
                raise ValueError(f"write_npz_stream: member {key!r} holds Python objects")
            info = zipfile.ZipInfo(key + ".npy", date_time=ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            with archive.open(info, "w", force_zip64=True) as f:
                npy_format.write_array_header_1_0(f, _header(tuple(shape), dtype))
                for part in parts:
                    _write_rows(f, np.reshape(part, (1, -1)) if len(part.shape) == 0 else part, dtype)
