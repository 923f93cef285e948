"""pyproject.toml declares what setuptools would otherwise warn about."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _project():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_licence_is_an_spdx_string():
    licence = _project()["project"]["license"]
    assert isinstance(licence, str) and licence == "BSD-3-Clause"


def test_every_data_folder_of_models_is_a_declared_package_with_its_files():
    tool = _project()["tool"]["setuptools"]
    packages, data = set(tool["packages"]), tool["package-data"]
    for folder in sorted(p for p in (ROOT / "models").iterdir() if p.is_dir() and p.name != "__pycache__"):
        name = f"dexter_drake.models.{folder.name}"
        assert name in packages, name
        suffixes = {f.suffix for f in folder.iterdir() if f.is_file()}
        patterns = data.get(name, [])
        for suffix in suffixes:
            assert f"*{suffix}" in patterns, (name, suffix)


def test_notebook_extra_is_pinned_and_installed_by_make_test():
    extra = _project()["project"]["optional-dependencies"]["notebook"]
    assert extra and all("==" in r for r in extra)
    assert "notebook" in _make_test_extras()


def _make_test_extras() -> set[str]:
    """The extras the Makefile's `pip install -e ".[...]"` line installs."""
    found = re.findall(r'pip install[^\n]*-e "\.\[([a-z,]+)\]"', (ROOT / "Makefile").read_text())
    assert len(found) == 1, found
    return set(found[0].split(","))


def test_every_extra_is_pinned_and_installed_by_make_test():
    extras = _project()["project"]["optional-dependencies"]
    assert set(extras) <= _make_test_extras()
    assert all("==" in r for reqs in extras.values() for r in reqs)
