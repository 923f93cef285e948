"""A compressed .npz written member by member and chunk by chunk, never whole in memory.

`write_npz_stream(path, members)` gives the same archive as
`numpy.savez_compressed(path, **{k: numpy.stack(v)})` (the same .npy members, the
same deflate stream), but a member given as a sequence of per-trial arrays is
written trial by trial, `CHUNK_BYTES` at a time, so the stacked array is never
built: memory stays at one chunk whatever the run's length. Each zip entry carries
the fixed timestamp numpy's writer gives it (`ZIP_TIME`), so equal arrays give equal
bytes, and the archive is byte for byte numpy's (`tests/test_memory.py` checks it).

With `stored_above=R`, a member of more than R rows is stored uncompressed instead
(still an archive `numpy.load` reads), so that `stored_members` can say where its
array data lies in the file and a reader can take a slice of rows in place
(`step_columns.ColumnFile`: the trial store's long columns).
"""

from __future__ import annotations

import os
import struct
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


def _is_array(v) -> bool:
    """A numpy array, or anything with shape, dtype and row slices (`step_columns.ColumnFile`)."""
    return isinstance(v, np.ndarray) or (hasattr(v, "shape") and hasattr(v, "dtype"))


def write_npz_stream(path, members: Mapping[str, np.ndarray | Sequence[np.ndarray]],
                     stored_above: int | None = None) -> None:
    """Writes a compressed .npz at `path` (a file path, not written atomically: a scratch
    file the caller moves; or a binary file object).

    Args:
        members: name -> an array (written as it is), or a list of equally shaped
            arrays (written as their stack along a new first axis, one at a time).
        stored_above: members of more than this many rows are stored uncompressed
            (None: every member compressed, numpy's archive).
    """
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
        for key, value in members.items():
            parts = [value] if _is_array(value) else [v if _is_array(v) else np.asanyarray(v) for v in value]
            if not parts:
                raise ValueError(f"write_npz_stream: member {key!r} has no arrays")
            if _is_array(value):
                shape, dtype = tuple(value.shape), np.dtype(value.dtype)
            else:
                shape, dtype = (len(parts),) + tuple(parts[0].shape), np.result_type(*(p.dtype for p in parts))
                if any(p.shape != parts[0].shape for p in parts):
                    raise ValueError(f"write_npz_stream: member {key!r} has arrays of different shapes")
            if dtype.hasobject:
                raise ValueError(f"write_npz_stream: member {key!r} holds Python objects")
            info = zipfile.ZipInfo(key + ".npy", date_time=ZIP_TIME)
            long = stored_above is not None and len(shape) > 0 and shape[0] > stored_above
            info.compress_type = zipfile.ZIP_STORED if long else zipfile.ZIP_DEFLATED
            with archive.open(info, "w", force_zip64=True) as f:
                npy_format.write_array_header_1_0(f, _header(tuple(shape), dtype))
                for part in parts:
                    _write_rows(f, np.reshape(part, (1, -1)) if len(part.shape) == 0 else part, dtype)


def stored_members(path: str | os.PathLike) -> dict[str, tuple[int, np.dtype, tuple[int, ...]]]:
    """Each uncompressed C-order .npy member of the .npz at `path`: name (without .npy) ->
    (offset in the file of its array data, dtype, shape). Raises on a damaged archive."""
    out = {}
    with open(path, "rb") as f, zipfile.ZipFile(f) as archive:
        for info in archive.infolist():
            if info.compress_type != zipfile.ZIP_STORED or not info.filename.endswith(".npy"):
                continue
            f.seek(info.header_offset)
            local = f.read(30)  # the local file header: signature ... name length, extra length
            if len(local) < 30 or local[:4] != b"PK\x03\x04":
                raise zipfile.BadZipFile(f"{info.filename}: no local header")
            name_len, extra_len = struct.unpack("<HH", local[26:30])
            start = info.header_offset + 30 + name_len + extra_len
            f.seek(start)
            version = npy_format.read_magic(f)
            read = npy_format.read_array_header_1_0 if version == (1, 0) else npy_format.read_array_header_2_0
            shape, fortran, dtype = read(f)
            offset = f.tell()
            if fortran or dtype.hasobject or offset - start + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize \
                    != info.file_size:
                continue  # read whole, not in place
            out[info.filename[:-4]] = (offset, dtype, tuple(shape))
    return out
