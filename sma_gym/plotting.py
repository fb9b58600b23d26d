"""Plots of one episode: θ and θ_ref, V, T, σ and ξ against time (matplotlib, imported lazily)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sma_gym.params import SMAArmParams

__all__ = ["episode_arrays", "plot_episode"]


def episode_arrays(infos: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """Stack the env's info dicts into arrays: time, theta, omega, T, sigma, xi, reference, voltage."""
    if len(infos) == 0:
        raise ValueError("plot_episode needs at least one info dict, got none")
    state = np.array([i["state"] for i in infos])
    return {
        "time": np.array([i["time"] for i in infos]),
        "theta": state[:, 0],
        "omega": state[:, 1],
        "T": state[:, 2],
        "sigma": state[:, 3],
        "xi": state[:, 4],
        "reference": np.array([i["reference"] for i in infos]),
        "voltage": np.array([i["voltage"] for i in infos]),
    }


def plot_episode(
    infos: Sequence[Mapping[str, Any]],
    path: str | Path | None = None,
    params: SMAArmParams | None = None,
    title: str | None = None,
):
    """Draw θ/θ_ref (deg), V, T (with T_max), σ (MPa) and ξ of one episode; save if ``path``.

    ``infos`` are the info dicts of `reset` and each `step`, in order. Returns the Figure.
    """
    import matplotlib

    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    params = SMAArmParams() if params is None else params
    a = episode_arrays(infos)
    t = a["time"]
    fig, axes = plt.subplots(5, 1, sharex=True, figsize=(8, 10), constrained_layout=True)
    axes[0].plot(t, np.degrees(a["theta"]), label="θ")
    axes[0].plot(t, np.degrees(a["reference"]), "--", color="0.4", label="θ_ref")
    axes[0].set_ylabel("angle (deg)")
    axes[0].legend(loc="best")
    axes[1].step(t, a["voltage"], where="pre", color="C1")
    axes[1].set_ylabel("V (V)")
    axes[2].plot(t, a["T"], color="C3")
    axes[2].axhline(params.T_max, color="C3", ls=":", label="T_max")
    axes[2].set_ylabel("T (°C)")
    axes[2].legend(loc="best")
    axes[3].plot(t, a["sigma"] / 1e6, color="C2")
    axes[3].axhline(params.sigma_max / 1e6, color="C2", ls=":", label="σ_max")
    axes[3].set_ylabel("σ (MPa)")
    axes[3].legend(loc="best")
    axes[4].plot(t, a["xi"], color="C4")
    axes[4].set_ylabel("ξ (–)")
    axes[4].set_ylim(-0.05, 1.05)
    axes[4].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    if path is not None:
        save_figure(fig, path)
    return fig


def save_figure(fig, path: str | Path) -> Path:
    """Save atomically (temporary file, then rename) and close the figure."""
    import matplotlib.pyplot as plt

    from sma_gym._io import atomic_write

    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format=fmt), suffix=path.suffix)
    plt.close(fig)
    return path
