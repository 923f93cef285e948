"""Atomic writes: results and memories are never left half-written, alone or as a folder.

Each file writer writes a temporary file in the destination folder and renames it
over the destination (`os.replace` is atomic on POSIX), so a crash or a bad input
never destroys what was already there. `write_folder` does the same for a whole
folder of files: it fills a temporary sibling folder and swaps it into place.

Temporaries are named `.<name>.partial-<pid>-<random>` (a replaced folder, while
it is being swapped out, `.<name>.replaced-<pid>-<random>`), so
`clean_leftovers` can recognise those of a killed process (whose pid is gone) and
remove them, or restore a folder a kill caught half-swapped.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import io
import json
import os
import re
import secrets
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator, Mapping

PARTIAL = ".partial-"
REPLACED = ".replaced-"
_LEFTOVER = re.compile(r"^\.(?P<name>.+)(?P<kind>\.partial-|\.replaced-)(?P<pid>\d+)-[0-9a-z_]+(\.[A-Za-z0-9]+)?$")


def _mark(name: str, kind: str = PARTIAL) -> str:
    return f".{name}{kind}{os.getpid()}-{secrets.token_hex(4)}"


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yields a temporary path beside `path`; on success renames it onto `path`.

    The temporary name keeps `suffix` (e.g. ".npz", ".html") for writers that
    choose their format by extension. On an exception the temporary file is
    removed and `path` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=_mark(path.name) + "_", suffix=suffix or path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o644)  # mkstemp makes 0600; results are ordinary files
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Writes `data` to `path` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def write_text(path: str | os.PathLike, text: str) -> None:
    """Writes UTF-8 `text` to `path` atomically."""
    write_bytes(path, text.encode("utf-8"))


def json_bytes(obj: Any) -> bytes:
    """`obj` as indented, key-sorted JSON (byte-stable for equal inputs; NaN refused)."""
    return (json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Writes `obj` as `json_bytes` atomically."""
    write_bytes(path, json_bytes(obj))


def npz_bytes(**arrays: Any) -> bytes:
    """Numpy arrays as the bytes of a compressed .npz."""
    import numpy as np

    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def write_npz(path: str | os.PathLike, **arrays: Any) -> None:
    """Writes numpy arrays to a compressed .npz atomically."""
    write_bytes(path, npz_bytes(**arrays))


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swaps two paths (Linux renameat2 RENAME_EXCHANGE); False if unsupported."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def scratch_path(folder: str | os.PathLike, name: str) -> Path:
    """A temporary file path beside `folder` for a file of it written before the folder is
    (a streamed `trials.npz`); named so that `clean_leftovers` removes it if the writer dies."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    return folder.parent / _mark(f"{folder.name}-{name}")


def write_folder(folder: str | os.PathLike, files: Mapping[str, bytes | Path]) -> None:
    """Writes `files` (name -> bytes, or a `Path` to a file on the same file system, which is
    moved in) as the whole content of `folder`, atomically.

    The files go into a temporary sibling folder, are flushed to disk, and the
    sibling then takes `folder`'s place (an atomic exchange where the system has
    one, else two renames that `clean_leftovers` can undo). A reader sees the
    old folder or the new one, never a mixture; whatever else was in an old
    `folder` is gone with it.
    """
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.parent / _mark(folder.name)
    tmp.mkdir()
    try:
        for name, data in files.items():
            if Path(name).name != name or name in (".", ".."):
                raise ValueError(f"write_folder: {name!r} is not a plain file name")
            if isinstance(data, Path):
                os.replace(data, tmp / name)
                fd = os.open(tmp / name, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
                continue
            with open(tmp / name, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        _fsync_dir(tmp)
        if folder.exists() and _exchange(tmp, folder):
            _fsync_dir(folder.parent)
            shutil.rmtree(tmp)
            return
        if folder.exists():
            old = folder.parent / _mark(folder.name, REPLACED)
            os.rename(folder, old)
            os.rename(tmp, folder)
            _fsync_dir(folder.parent)
            shutil.rmtree(old)
        else:
            os.rename(tmp, folder)
            _fsync_dir(folder.parent)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_leftovers(folder: str | os.PathLike) -> list[Path]:
    """Removes the temporaries of killed writers in `folder` and in its sub-folders.

    A folder a kill caught between the two renames of `write_folder` (the old one
    moved aside, the new one not yet in place) is restored. Temporaries of live
    processes are left alone. Returns what was removed or restored.
    """
    root = Path(folder)
    if not root.is_dir():
        return []
    done = []
    for parent in [root, *(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))]:
        for entry in sorted(parent.iterdir()):
            m = _LEFTOVER.match(entry.name)
            if not m or _alive(int(m.group("pid"))):
                continue
            target = parent / m.group("name")
            if m.group("kind") == REPLACED and entry.is_dir() and not target.exists():
                os.rename(entry, target)
            elif entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            done.append(entry)
    return done
