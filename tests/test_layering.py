"""The layers say what may import what (docs/control_basis.md, "Where things live").

The library (`dexter_drake/*.py`) imports no `systems/`, `diagrams/` or `app/`;
`systems/` imports the library (and other systems) only; `diagrams/` imports
the library, systems and other diagrams; the application (`dexter_drake/app/`)
may import everything and nothing imports it. Every import counts, including
those inside functions, and the module graph has no cycle. The source is read
with `ast` because `pyproject.toml` maps `systems/` and `diagrams/` onto
`dexter_drake.systems` and `dexter_drake.diagrams`, which path-based tools
cannot follow.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: folder -> (import prefix, layer)
FOLDERS = {
    ROOT / "dexter_drake": ("dexter_drake", "library"),
    ROOT / "dexter_drake" / "app": ("dexter_drake.app", "app"),
    ROOT / "systems": ("dexter_drake.systems", "systems"),
    ROOT / "diagrams": ("dexter_drake.diagrams", "diagrams"),
}

#: layer -> the layers it may import
ALLOWED = {
    "library": {"library"},
    "systems": {"library", "systems"},
    "diagrams": {"library", "systems", "diagrams"},
    "app": {"library", "systems", "diagrams", "app"},
}


def layer_of(module: str) -> str | None:
    """The layer of a dotted module name inside the package (None: outside it)."""
    if module == "dexter_drake.models" or module.startswith("dexter_drake.models."):
        return "library"  # data files only
    for prefix, layer in (("dexter_drake.app", "app"), ("dexter_drake.systems", "systems"),
                          ("dexter_drake.diagrams", "diagrams"), ("dexter_drake", "library")):
        if module == prefix or module.startswith(prefix + "."):
            return layer
    return None


def source_modules(folders=FOLDERS) -> dict[str, tuple[Path, str]]:
    """Dotted module name -> (file, layer) for every source file of the package."""
    out = {}
    for folder, (prefix, layer) in folders.items():
        for path in sorted(folder.glob("*.py")):
            name = prefix if path.stem == "__init__" else f"{prefix}.{path.stem}"
            out[name] = (path, layer)
    return out


def imports_of(path: Path, module: str, known: set[str]) -> list[tuple[int, str]]:
    """(line, imported package module) for every import in a file, local ones included."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module if path.stem == "__init__" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
            # `from pkg import name` imports the submodule pkg.name where one exists.
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for target in targets:
            if layer_of(target) is not None:
                found.append((node.lineno, target))
    return found


def violations(modules: dict[str, tuple[Path, str]]) -> list[str]:
    """Every import that breaks the layer rules, as 'file:line: a imports b (layer -> layer)'."""
    known = set(modules)
    bad = []
    for name, (path, layer) in modules.items():
        for line, target in imports_of(path, name, known):
            other = layer_of(target)
            if other not in ALLOWED[layer]:
                shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
                bad.append(f"{shown}:{line}: {name} imports {target} ({layer} -> {other})")
    return bad


def cycles(modules: dict[str, tuple[Path, str]]) -> list[list[str]]:
    """The import cycles among the package's modules (each as a list of names)."""
    known = set(modules)
    graph = {name: sorted({t for _, t in imports_of(path, name, known) if t in known and t != name})
             for name, (path, _) in modules.items()}
    found, state = [], {}

    def visit(node, stack):
        state[node] = "open"
        stack.append(node)
        for nxt in graph[node]:
            if state.get(nxt) == "open":
                found.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = "done"

    for node in graph:
        if node not in state:
            visit(node, [])
    return found


def test_every_import_respects_the_layers():
    assert violations(source_modules()) == []


def test_the_module_graph_has_no_cycle():
    assert cycles(source_modules()) == []


def test_the_check_sees_the_four_layers():
    layers = {layer for _, layer in source_modules().values()}
    assert layers == {"library", "systems", "diagrams", "app"}
    assert len(source_modules()) > 40


@pytest.mark.parametrize("planted,layer", [
    ("def f():\n    from dexter_drake.systems import controllers\n", "library"),
    ("import dexter_drake.diagrams.station\n", "library"),
    ("from dexter_drake.app import cli\n", "systems"),
    ("def f():\n    from dexter_drake.diagrams import station\n", "systems"),
    ("from dexter_drake.app.reproduce import reproduce\n", "diagrams"),
])
def test_a_planted_import_across_the_layers_is_caught(tmp_path, planted, layer):
    prefix = {"library": "dexter_drake", "systems": "dexter_drake.systems",
              "diagrams": "dexter_drake.diagrams"}[layer]
    (tmp_path / "planted.py").write_text(planted)
    modules = dict(source_modules())
    modules[f"{prefix}.planted"] = (tmp_path / "planted.py", layer)
    found = [v for v in violations(modules) if ".planted imports" in v]
    assert len(found) == 1


def test_a_planted_cycle_is_caught(tmp_path):
    (tmp_path / "a.py").write_text("def f():\n    from dexter_drake import b\n")
    (tmp_path / "b.py").write_text("from dexter_drake import a\n")
    modules = {"dexter_drake.a": (tmp_path / "a.py", "library"),
               "dexter_drake.b": (tmp_path / "b.py", "library")}
    assert cycles(modules) == [["dexter_drake.a", "dexter_drake.b", "dexter_drake.a"]]

