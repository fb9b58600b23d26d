"""``sma-gym benchmark``: the standard scenarios (`training.benchmark`), or, with ``--robustness
N``, the Monte Carlo over drawn plants (`training.robustness`), or, with ``--score``, one score
per difficulty level (`training.score`), on the same arguments."""

from __future__ import annotations

import argparse

from training import benchmark, robustness, score
from training.cli import UsageError

__all__ = ["HELP", "add_arguments", "run"]

HELP = benchmark.HELP
add_arguments = benchmark.add_arguments


def run(args: argparse.Namespace) -> int:
    if getattr(args, "score", False):
        if getattr(args, "robustness", None):
            raise UsageError("--score and --robustness are two studies: give one of them")
        return score.run(args)
    if getattr(args, "robustness", None):
        return robustness.run(args)
    return benchmark.run(args)
