"""The ``sma-gym`` command line: one subcommand per module of this package.

Each subcommand module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``, and keeps heavy imports (torch, SB3, python-control) inside ``run``.
"""

from __future__ import annotations

import argparse
import sys
from importlib import import_module

# subcommand -> module that implements it
COMMANDS = {
    "demo": "training.demo",
    "benchmark": "training.benchmark",
    "train": "training.train",
    "evaluate": "training.evaluate",
    "reproduce": "training.reproduce",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sma-gym",
        description="sma-gym: control and RL testbed of an SMA-wire actuated robotic arm.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in COMMANDS.items():
        module = import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
