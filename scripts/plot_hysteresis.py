"""Draw the plant's quasi-static hysteresis loop and a minor loop (docs/model.md §5).

Usage: ``python scripts/plot_hysteresis.py [--out docs/img/hysteresis.png]``. Prints the
10/50/90 % crossing temperatures of both branches.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sma_gym.plotting import save_figure
from sma_gym.quasi_static import quasi_static_loop, stroke_crossings


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, allow_abbrev=False)
    parser.add_argument("--out", type=Path, default=Path("docs/img/hysteresis.png"))
    args = parser.parse_args(argv)
    major = quasi_static_loop()
    minor = quasi_static_loop(T_reverse=86.0, T_bottom=56.0)
    crossings = stroke_crossings(major)
    for branch, temps in crossings.items():
        print(f"{branch:>8}: 10/50/90 % of the stroke at " + " / ".join(f"{t:.1f}" for t in temps) + " °C")
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for loop, style, label in (
        (major, "-", "major loop"),
        (minor, "--", "minor loop (86 °C → 56 °C → 110 °C)"),
    ):
        ax1.plot(loop.temperature, np.degrees(loop.theta), style, label=label)
        ax2.plot(loop.temperature, loop.xi, style, label=label)
    ax1.set_xlabel("wire temperature T (°C)")
    ax1.set_ylabel("arm angle θ (deg)")
    ax2.set_xlabel("wire temperature T (°C)")
    ax2.set_ylabel("martensite fraction ξ")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
    fig.suptitle("Quasi-static loop of SMAArm-v0's plant, T ramped at 0.1 °C/s")
    save_figure(fig, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
