"""The `dexter-drake` command line.

Each group of subcommands lives in its own `dexter_drake.cli_*` module with a
`register(subparsers)` function that adds its parsers and sets `func`. Those
modules keep heavy imports (pydrake) inside their functions so that `--help` and
argument errors stay fast.

`main` is the one error boundary of every subcommand, present and future:

* an expected failure -- bad input (a `ConfigError` naming the file or option,
  the field and the reason), a bad option (`UsageError`, argparse's errors
  included), an option out of its bounds (`OPTION_BOUNDS`, checked for every
  subcommand that has the option), an unusable file or folder (`OSError`), a
  resource limit (`MemoryError`) -- prints one line and exits with status 2;
* anything else is a bug: one line with the path of a saved traceback, status 1.
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import sys
import tempfile
import traceback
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
    "dexter_drake.app.cli_compare",  # compare
    "dexter_drake.app.cli_claims",  # claims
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
    """argparse with its errors raised as UsageError, so `main` prints them as one line
    naming the subcommand they were given to (an unknown option too).

    Subcommand parsers are made with the same class, so this holds for all of them."""

    def error(self, message: str):
        usage = " ".join(self.format_usage().split())
        raise UsageError(f"{self.prog}: {message[:300]} ({usage}; see {self.prog} --help)")

    def parse_args(self, args=None, namespace=None):
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            command = self._subcommands.choices.get(getattr(parsed, "command", None), self)
            command.error(f"unrecognized arguments: {' '.join(extras)}")
        return parsed


#: Bounds of numeric options, checked by `main` for every subcommand that has them
#: (dest: (lowest, highest)). `--jobs` is also capped at the usable cores unless `--force`.
OPTION_BOUNDS = {
    "seed": (0, 2 ** 63 - 1),  # numpy's SeedSequence takes non-negative integers
    "trials": (1, 10 ** 6),
    "actions": (1, 10 ** 7),
    "episodes": (1, 10 ** 6),
    "jobs": (1, 1024),
}


def usable_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def check_options(args: argparse.Namespace) -> None:
    """UsageError for an option outside `OPTION_BOUNDS` or `--jobs` above the cores."""
    for dest, (low, high) in OPTION_BOUNDS.items():
        value = getattr(args, dest, None)
        if isinstance(value, int) and not low <= value <= high:
            raise UsageError(f"--{dest}: must be in [{low}, {high}], got {value}")
    jobs = getattr(args, "jobs", None)
    if isinstance(jobs, int) and jobs > usable_cores() and not getattr(args, "force", False):
        raise UsageError(f"--jobs: {jobs} workers on {usable_cores()} usable cores; "
                         "use at most that many, or add --force")


def _one_line(text: str, limit: int = 2000) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[:limit - 3] + "..."


def save_traceback(error: BaseException) -> str:
    """Writes the traceback of `error` to a new file in the temporary folder; its path."""
    fd, path = tempfile.mkstemp(prefix="dexter-drake-traceback-", suffix=".txt")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(f"dexter-drake {' '.join(sys.argv[1:])}\n")
        traceback.print_exception(type(error), error, error.__traceback__, file=f)
    return path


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
    """Runs one command; returns the exit status (0, 2 for expected failures, 1 for bugs)."""
    try:
        args = build_parser().parse_args(argv)
        check_options(args)
        result = args.func(args)
    except (ConfigError, UsageError) as e:
        print(f"dexter-drake: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except OSError as e:
        where = f"{e.filename}: " if e.filename else ""
        print(f"dexter-drake: error: {_one_line(where + (e.strerror or str(e)))}", file=sys.stderr)
        return 2
    except MemoryError:
        print("dexter-drake: error: out of memory (a resource limit): ask for fewer trials or actions",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dexter-drake: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - the boundary: every bug becomes one line and a file
        try:
            saved = f"traceback saved to {save_traceback(e)}"
        except OSError as io_error:
            saved = f"traceback not saved ({io_error.strerror})"
        print(f"dexter-drake: internal error: {_one_line(f'{type(e).__name__}: {e}', 200)} ({saved}; "
              "please report it)", file=sys.stderr)
        return 1
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
