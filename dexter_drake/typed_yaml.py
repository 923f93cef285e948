"""Loading YAML into dataclasses with Drake's typed loader, with errors that name the field.

`pydrake.common.yaml.yaml_load_typed` does the loading (defaults, nesting,
unknown-key rejection). Its messages do not always say which field failed, so the
raw document is first checked against the dataclass schema here, and the first
problem is reported as a `ConfigError` naming the file and the dotted field path.
Non-finite numbers are rejected everywhere: no field of ours is legitimately NaN.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from dexter_drake.bounded_parse import parse_yaml
from dexter_drake.errors import ConfigError, read_input_text

T = TypeVar("T")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


#: Integer fields hold counts and indices: int64, the type the arrays that use them have.
INT_LIMIT = 2 ** 63


def _describe(value: Any) -> str:
    """A short description of a parsed value, built without ever printing a large one."""
    if isinstance(value, dict):
        return f"a mapping of {len(value)} entries"
    if isinstance(value, list):
        return f"a list of {len(value)} items"
    if isinstance(value, str):
        text = repr(value[:40])
        return text if len(value) <= 40 else text[:-1] + "...'"
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= INT_LIMIT:
        return f"an integer of {value.bit_length()} bits"
    return repr(value)


def check_schema(raw: Any, schema: Any, path: str, file: str) -> None:
    """Raises ConfigError if `raw` (parsed YAML) does not fit `schema`."""
    origin = typing.get_origin(schema)
    args = typing.get_args(schema)
    if origin in (typing.Union, types.UnionType):
        if raw is None and type(None) in args:
            return
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                check_schema(raw, option, path, file)
                return
            except ConfigError as e:
                errors.append(e)
        raise errors[0]
    if dataclasses.is_dataclass(schema):
        if not isinstance(raw, dict):
            raise ConfigError(file, path, f"expected a mapping, got {_describe(raw)}")
        hints = typing.get_type_hints(schema)
        names = [f.name for f in dataclasses.fields(schema)]
        for key, value in raw.items():
            if key not in names:
                raise ConfigError(file, _join(path, str(key)),
                                  f"unknown field (known: {', '.join(names)})")
            check_schema(value, hints[key], _join(path, key), file)
        return
    if origin is list:
        if not isinstance(raw, list):
            raise ConfigError(file, path, f"expected a list, got {_describe(raw)}")
        for i, item in enumerate(raw):
            check_schema(item, args[0], f"{path}[{i}]", file)
        return
    if origin is dict:
        if not isinstance(raw, dict):
            raise ConfigError(file, path, f"expected a mapping, got {_describe(raw)}")
        for key, value in raw.items():
            check_schema(key, args[0], path, file)
            check_schema(value, args[1], _join(path, str(key)), file)
        return
    if schema is float:
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise ConfigError(file, path, f"expected a number, got {_describe(raw)}")
        if isinstance(raw, int) and abs(raw) >= INT_LIMIT:
            raise ConfigError(file, path, f"out of range, got {_describe(raw)}")
        if not math.isfinite(raw):
            raise ConfigError(file, path, f"must be finite, got {raw}")
        return
    if schema is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ConfigError(file, path, f"expected an integer, got {_describe(raw)}")
        if abs(raw) >= INT_LIMIT:
            raise ConfigError(file, path, f"out of range, got {_describe(raw)}")
        return
    if schema is bool:
        if not isinstance(raw, bool):
            raise ConfigError(file, path, f"expected true or false, got {_describe(raw)}")
        return
    if schema is str:
        if not isinstance(raw, str):
            raise ConfigError(file, path, f"expected a string, got {_describe(raw)}")
        return
    raise TypeError(f"check_schema: unsupported schema type {schema!r} at {path!r}")


def load_typed(schema: type[T], *, filename: str | Path | None = None,
               data: str | None = None, name: str = "<string>") -> T:
    """Loads `schema` from a YAML file or string; errors are `ConfigError`s.

    Args:
        schema: a dataclass type.
        filename: path of a YAML file (mutually exclusive with `data`).
        data: YAML text.
        name: how to name `data` in error messages.
    """
    from pydrake.common.yaml import yaml_load_typed

    if (filename is None) == (data is None):
        raise TypeError("give exactly one of filename or data")
    file = str(filename) if filename is not None else name
    if filename is not None:
        data = read_input_text(filename)
    raw = parse_yaml(data, file)
    if raw is None:
        raw = {}
    check_schema(raw, schema, "", file)
    try:
        return yaml_load_typed(schema=schema, data=data)
    except (RuntimeError, ValueError, TypeError) as e:  # pragma: no cover - caught above
        raise ConfigError(file, "", str(e)) from None
