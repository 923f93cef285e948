"""A run's result folder, `OUT/<name>/`: checked before the run, written whole after it.

* `check_output_folder`: before any work, `--out` must be a folder (or creatable
  as one) that this process can write; a `ConfigError` naming `--out` otherwise.
* `result_folder`: `OUT/<name>` for a checked name (`scenario.check_name`), and
  never a path outside OUT.
* `write_run`: the run's files and its `summary.json` go into a temporary sibling
  folder that replaces `OUT/<name>` only when complete (`atomic_io.write_folder`);
  `summary.json` lists the sha256 of every other file, so `verify_run` can tell a
  whole folder from a mixed one.
* `clean_leftovers` (`atomic_io`): the temporaries of killed runs go at the next start.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Mapping

from dexter_drake.atomic_io import clean_leftovers, json_bytes, write_folder
from dexter_drake.errors import ConfigError
from dexter_drake.scenario import check_name

#: Version of the result-folder layout written in every summary.json.
RESULT_FORMAT_VERSION = 1
SUMMARY = "summary.json"


def check_output_folder(out: str | os.PathLike, source: str = "--out") -> Path:
    """Checks that `out` is, or can be made, a folder this process writes into; removes the
    leftovers of killed runs in it. Creates nothing. ConfigError naming `source` otherwise."""
    if "\0" in str(out):
        raise ConfigError(source, "", "not a usable path (it holds a NUL byte)")
    path = Path(out).absolute()
    probe = path
    while not probe.exists():
        if probe.is_symlink():
            raise ConfigError(source, "", f"{probe} is a dangling symbolic link")
        probe = probe.parent
    if not probe.is_dir():
        what = "is" if probe == path else f"lies under {probe}, which is"
        raise ConfigError(source, "", f"{out} {what} not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(source, "", f"cannot write into {probe} (permission denied)")
    if probe == path:
        clean_leftovers(path)
    return path


def result_folder(out: str | os.PathLike, name: str, source: str = "name") -> Path:
    """OUT/<name> for a safe `name`; ConfigError (naming `source`) for anything path-like."""
    check_name(name, source)
    root = Path(out).absolute()
    folder = root / name
    if folder.parent != root:  # cannot happen for a checked name; a second line of defence
        raise ConfigError(source, "name", f"{name!r} would leave {out}")
    return folder


def sha256(data: bytes | Path) -> str:
    """The hex sha256 of bytes, or of a file's content (read a MiB at a time)."""
    if not isinstance(data, Path):
        return hashlib.sha256(data).hexdigest()
    digest = hashlib.sha256()
    with open(data, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_run(folder: Path, files: Mapping[str, bytes | Path], summary: Mapping[str, Any]) -> dict:
    """Writes a run's `files` (name -> bytes, or a `Path` to a scratch file moved in, e.g.
    `atomic_io.scratch_path`) and its summary as the whole of `folder`.

    Returns the summary as written: `summary` plus `result_format_version` and
    `files` (name -> sha256 of the bytes).
    """
    if SUMMARY in files:
        raise ValueError(f"write_run: {SUMMARY} is written from `summary`, not given as a file")
    written = dict(summary)
    written["result_format_version"] = RESULT_FORMAT_VERSION
    written["files"] = {name: sha256(data) for name, data in sorted(files.items())}
    write_folder(folder, {**files, SUMMARY: json_bytes(written)})
    return written


def verify_run(folder: str | os.PathLike) -> list[str]:
    """Problems that make `folder` not one run's whole output (empty list: whole)."""
    folder = Path(folder)
    try:
        summary = json.loads((folder / SUMMARY).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        return [f"{SUMMARY}: unreadable ({e})"]
    listed = summary.get("files")
    if not isinstance(listed, dict):
        return [f"{SUMMARY}: lists no files (written before result format {RESULT_FORMAT_VERSION})"]
    problems = []
    present = {p.name for p in folder.iterdir() if p.is_file()} - {SUMMARY}
    for name in sorted(present - set(listed)):
        problems.append(f"{name}: not listed in {SUMMARY}")
    for name, digest in sorted(listed.items()):
        path = folder / name
        if not path.is_file():
            problems.append(f"{name}: missing")
        elif sha256(path) != digest:
            problems.append(f"{name}: sha256 differs from {SUMMARY}'s")
    return problems
