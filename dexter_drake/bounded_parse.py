"""Parsing YAML and JSON text within bounds, before anything is built from it.

A small file can still describe a huge document: YAML aliases expand
exponentially ("billion laughs"), deep nesting exhausts the recursion limit, and
a 5000-digit integer cannot be printed or turned into a float. Both parsers here
check, before any value is converted or described, that the document has at
most `MAX_DEPTH` levels and (YAML) at most `MAX_NODES` nodes once its aliases are
expanded, and that integers have at most `MAX_INT_DIGITS` digits; every problem
is a `ConfigError` naming the file.
"""

from __future__ import annotations

import json
from typing import Any

import yaml

from dexter_drake.errors import ConfigError

#: libyaml's parser where PyYAML has it (about 10x faster), else the pure-Python one.
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

#: Deepest nesting of mappings and lists accepted (the shipped files use at most 5).
MAX_DEPTH = 32
#: Most nodes a YAML document may have with its aliases expanded (shipped: a few hundred).
MAX_NODES = 200_000
#: Most digits of an integer literal: any such integer converts to a finite float
#: (1.8e308 has 309 digits), so the loaders' range checks can name its field.
MAX_INT_DIGITS = 300


def _expanded_size(root: yaml.Node, file: str) -> None:
    """Raises ConfigError if the node graph is recursive, too deep or too large expanded."""
    size: dict[int, int] = {}
    depth: dict[int, int] = {}
    open_nodes: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if isinstance(node, yaml.ScalarNode):
            size[key], depth[key] = 1, 0
            continue
        children = ([n for pair in node.value for n in pair] if isinstance(node, yaml.MappingNode)
                    else list(node.value))
        if done:
            open_nodes.discard(key)
            size[key] = 1 + sum(size[id(c)] for c in children)
            depth[key] = 1 + max((depth[id(c)] for c in children), default=0)
            if depth[key] > MAX_DEPTH:
                raise ConfigError(file, "", f"nested more than {MAX_DEPTH} levels deep")
            if size[key] > MAX_NODES:
                raise ConfigError(file, "", f"expands to more than {MAX_NODES} values "
                                            "(aliases repeated too often)")
            continue
        if key in size:
            continue
        if key in open_nodes:
            raise ConfigError(file, "", "a YAML alias refers to a value that contains it")
        open_nodes.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in children if id(c) not in size)


def _check_scalar_ints(root: yaml.Node, file: str) -> None:
    seen: set[int] = set()
    stack = [root]
    while stack:
        node = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.ScalarNode):
            if node.tag == "tag:yaml.org,2002:int" and len(node.value.lstrip("+-")) > MAX_INT_DIGITS:
                mark = node.start_mark
                raise ConfigError(file, "", f"integer at line {mark.line + 1} has more than "
                                            f"{MAX_INT_DIGITS} digits")
        elif isinstance(node, yaml.MappingNode):
            stack.extend(n for pair in node.value for n in pair)
        else:
            stack.extend(node.value)


def _check_event_depth(text: str, file: str) -> None:
    """ConfigError as soon as the parser's events open more than MAX_DEPTH collections."""
    depth = 0
    for event in yaml.parse(text, Loader=_LOADER):
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_DEPTH:
                raise ConfigError(file, "", f"nested more than {MAX_DEPTH} levels deep")
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1


def parse_yaml(text: str, file: str) -> Any:
    """The plain data of a YAML document (None if empty), after the bounds checks."""
    loader = None
    try:
        try:
            _check_event_depth(text, file)  # before the (recursive) composer sees the nesting
            loader = _LOADER(text)
            node = loader.get_single_node()
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
            problem = getattr(e, "problem", None) or str(e).splitlines()[0]
            raise ConfigError(file, "", f"broken YAML{where}: {problem}") from None
        if node is None:
            return None
        _expanded_size(node, file)
        _check_scalar_ints(node, file)
        try:
            return loader.construct_document(node)
        except yaml.YAMLError as e:
            raise ConfigError(file, "", f"broken YAML: {str(e).splitlines()[0]}") from None
    finally:
        if loader is not None:
            loader.dispose()


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise ValueError(f"an integer with more than {MAX_INT_DIGITS} digits")
    return int(text)


def _json_depth(data: Any) -> int:
    deepest = 0
    stack = [(data, 1)]
    while stack:
        value, d = stack.pop()
        if isinstance(value, dict):
            children = value.values()
        elif isinstance(value, list):
            children = value
        else:
            continue
        deepest = max(deepest, d)
        if deepest > MAX_DEPTH:
            return deepest
        stack.extend((c, d + 1) for c in children)
    return deepest


def parse_json(text: str, file: str) -> Any:
    """The data of a JSON document, after the bounds checks.

    NaN and Infinity parse (as Python's json does), so that the loader's field
    checks, which all require finite numbers, can name the field that holds them."""
    try:
        data = json.loads(text, parse_int=_bounded_int)
    except RecursionError:
        raise ConfigError(file, "", f"nested more than {MAX_DEPTH} levels deep") from None
    except json.JSONDecodeError as e:
        raise ConfigError(file, "", f"not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
    except ValueError as e:
        raise ConfigError(file, "", f"not valid JSON: {e}") from None
    if _json_depth(data) > MAX_DEPTH:
        raise ConfigError(file, "", f"nested more than {MAX_DEPTH} levels deep")
    return data
