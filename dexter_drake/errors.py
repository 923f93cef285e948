"""Errors raised on bad input, and the one way user input files are read.

Every error about user input names the file, the field and the reason, so the CLI
can print one line and exit with status 2 (see `dexter_drake.app.cli`).
"""

from __future__ import annotations

import os
import stat

#: The largest input file read (scenarios, calibrations, policies, memories), bytes.
#: The shipped ones are at most a few tens of kB; a limit keeps a mistaken or hostile
#: file from exhausting memory before it is even parsed.
MAX_INPUT_BYTES = 4 * 1024 * 1024


class ConfigError(ValueError):
    """Bad user input: a scenario, calibration, policy or memory file, or an option.

    Args:
        file: the path of the offending file, or the option (e.g. "--set"), or
            "<string>" for in-memory data.
        field: dotted path of the offending field, e.g. "objects[1].colour";
            empty when the whole file is at fault (e.g. broken YAML).
        reason: what is wrong, in words.
    """

    def __init__(self, file: str, field: str, reason: str):
        self.file = str(file)
        self.field = field
        self.reason = reason
        where = f"{self.file}: {field}" if field else self.file
        super().__init__(f"{where}: {reason}")


def read_input_text(path, max_bytes: int = MAX_INPUT_BYTES) -> str:
    """Reads a user's input file as UTF-8 text; ConfigError naming the file otherwise.

    Only regular files are read (a FIFO would block for ever, a directory is a
    mistake), at most `max_bytes` of them, and the bytes must be UTF-8.
    """
    file = str(path)
    try:
        info = os.stat(path)
    except OSError as e:
        raise ConfigError(file, "", f"cannot read: {e.strerror or e}") from None
    except ValueError as e:  # e.g. an embedded NUL byte in the path
        raise ConfigError(file.replace("\0", "\\0"), "", f"not a usable path: {e}") from None
    if stat.S_ISDIR(info.st_mode):
        raise ConfigError(file, "", "is a directory, expected a file")
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(file, "", "is not a regular file (a FIFO, socket or device is not read)")
    if info.st_size > max_bytes:
        raise ConfigError(file, "", f"is {info.st_size} bytes, more than the limit of {max_bytes}")
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as e:
        raise ConfigError(file, "", f"cannot read: {e.strerror or e}") from None
    if len(data) > max_bytes:
        raise ConfigError(file, "", f"is more than the limit of {max_bytes} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(file, "", f"is not UTF-8 text (byte {e.start}: {e.reason})") from None

