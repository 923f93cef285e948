"""Errors raised on bad input.

Every error about user input names the file, the field and the reason, so the CLI
can print one line and exit with status 2 (see `dexter_drake.app.cli`).
"""

from __future__ import annotations


class ConfigError(ValueError):
    """Bad user input: a scenario, calibration, policy or memory file.

    Args:
        file: the path of the offending file (or "<string>" for in-memory data).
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


def read_input_text(path) -> str:
    """Reads a user's input file as UTF-8; a ConfigError naming the file if it cannot be read."""
    from pathlib import Path

    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(str(path), "", f"cannot read: {e.strerror or e}") from None
