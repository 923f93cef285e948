"""The `dexter-drake` command line.

Each group of subcommands lives in its own `dexter_drake.cli_*` module with a
`register(subparsers)` function that adds its parsers and sets `func`. Those
modules keep heavy imports (pydrake) inside their functions so that `--help` and
argument errors stay fast.

Bad input (a `ConfigError`) prints one line naming the file, the field and the
reason, and exits with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import platform
import sys
from importlib import metadata

from dexter_drake.errors import ConfigError

# Modules that contribute subcommands, in the order they appear in --help.
COMMAND_MODULES = (
    "dexter_drake.app.cli_station",  # graph, view
    "dexter_drake.app.cli_explore",  # reproduce, explore
    "dexter_drake.app.cli_schema",  # learn-schema, run-schema
    "dexter_drake.app.cli_report",  # report; graph exploration
    "dexter_drake.app.plot",  # plot
    "dexter_drake.app.cli_stability",  # stability
)


class UsageError(Exception):
    """A bad combination of command-line options (exit status 2)."""


def version_text() -> str:
    """The package's, Drake's and Python's versions, on one line (`--version`)."""

    def installed(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"

    return (f"dexter-drake {installed('dexter-drake')} (drake {installed('drake')}, "
            f"Python {platform.python_version()})")


class _Parser(argparse.ArgumentParser):
    """Reports an unknown option with the usage of the subcommand it was given to."""

    def parse_args(self, args=None, namespace=None):
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            command = self._subcommands.choices.get(getattr(parsed, "command", None), self)
            command.error(f"unrecognized arguments: {' '.join(extras)}")
        return parsed


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="dexter-drake",
        description="Affordance exploration with an intrinsic reward (Hart, ICDL 2009) on Drake.",
        epilog="Run `dexter-drake COMMAND --help` for a command's options.")
    parser.add_argument("--version", action="version", version=version_text())
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    parser._subcommands = subparsers
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except (ConfigError, UsageError) as e:
        print(f"dexter-drake: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dexter-drake: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
