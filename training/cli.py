"""The ``sma-gym`` command line: one subcommand per module of this package.

Each subcommand module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``, and keeps heavy imports (torch, SB3, python-control) inside ``run``.

A mistake in what the user asked for (a path that holds no policy, an unknown name, a run folder
already in use) is raised by the subcommand as `UsageError`; `main` prints it as one line,
``sma-gym <command>: error: …``, and exits with status 2, as argparse does for a bad flag.
Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from importlib import import_module
from pathlib import Path

__all__ = [
    "COMMANDS",
    "UsageError",
    "add_out_argument",
    "build_parser",
    "fraction",
    "main",
    "names",
    "nonnegative_int",
    "positive_float",
    "positive_int",
]

# subcommand -> module that implements it
COMMANDS = {
    "demo": "training.demo",
    "benchmark": "training.benchmark_command",
    "train": "training.train",
    "evaluate": "training.evaluate",
    "reproduce": "training.reproduce",
    "sweep": "training.sweep",
    "record": "training.record",
    "identify": "training.identify",
}
EPILOG = (
    "Outputs go under the current directory unless --out names another folder: results/benchmark/, "
    "results/demo/ and results/reproduce/; sma-gym train writes its run folders to runs/."
)


class UsageError(ValueError):
    """A mistake in the command line: `main` prints it as ``sma-gym <command>: error: …`` and
    exits with status 2. A ValueError, so library callers can catch it as one."""


def names(value: str | None, known: Sequence[str], what: str) -> list[str]:
    """The comma-separated names in ``value`` (None: all of ``known``); an unknown one, or none,
    raises `UsageError` naming ``what`` and the known names."""
    if value is None:
        return list(known)
    picked = [v.strip() for v in value.split(",") if v.strip()]
    unknown = [n for n in picked if n not in known]
    if unknown or not picked:
        given = ", ".join(map(repr, unknown)) if unknown else repr(value)
        raise UsageError(f"unknown {what} {given}; expected some of {', '.join(known)}")
    return picked


def add_out_argument(parser: argparse.ArgumentParser, folder: str) -> None:
    """``--out``: the output folder, default ``folder`` (a relative path) in the current directory."""
    help_ = f"output folder (default {folder} in the current directory)"
    parser.add_argument("--out", type=Path, default=Path(folder), help=help_)


def _number(text: str, convert, ok, expected: str):
    """``convert(text)`` if it parses and passes ``ok``, else argparse.ArgumentTypeError saying
    what was ``expected``."""
    try:
        value = convert(text)
    except ValueError:
        value = None
    if value is None or not ok(value):
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0 (a seed)."""
    return _number(text, int, lambda v: v >= 0, "an integer >= 0")


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (a count)."""
    return _number(text, int, lambda v: v >= 1, "an integer >= 1")


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _number(text, float, lambda v: 0 < v < math.inf, "a finite number > 0")


def fraction(text: str) -> float:
    """argparse type: a number in (0, 1] (the factor that shortens the benchmark's scenarios)."""
    return _number(text, float, lambda v: 0 < v <= 1, "a number in (0, 1]")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sma-gym",
        description="sma-gym: control and RL testbed of an SMA-wire actuated robotic arm.",
        epilog=EPILOG,
        allow_abbrev=False,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in COMMANDS.items():
        module = import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP, allow_abbrev=False)
        module.add_arguments(p)
        p.set_defaults(_run=module.run, _parser=p)
    return parser


def main(argv: list[str] | None = None) -> int:
    args, unknown = build_parser().parse_known_args(argv)
    parser: argparse.ArgumentParser = args._parser
    if unknown:  # with the subcommand's usage, not the top level's
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    try:
        return int(args._run(args) or 0)
    except UsageError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # `python -m training.cli`: the package's module, so UsageError is one class
    from training.cli import main as package_main

    sys.exit(package_main())
