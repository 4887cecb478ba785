"""The Pareto-front chart: the trade-off, the desirability optimum, the design runs and the limits."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from beakplanter.atomic import atomic_path


def plot_front(path: str | os.PathLike, names: Sequence[str], front_y: np.ndarray, front_d: np.ndarray,
               optimum: Sequence[float], observed: Sequence[np.ndarray], D: float, goals=()) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    try:
        sc = ax.scatter(front_y[:, 0], front_y[:, 1], c=front_d, cmap="viridis", vmin=0, vmax=1, s=14,
                        zorder=3, label="Pareto front (model)")
        ax.plot(front_y[:, 0], front_y[:, 1], color="0.5", lw=0.8, zorder=2)
        fig.colorbar(sc, ax=ax, label="overall desirability D")
        obs0, obs1 = (np.asarray(o, dtype=float) for o in observed)
        if obs0.size and obs0.size == obs1.size:
            ax.scatter(obs0, obs1, facecolors="none", edgecolors="tab:blue", s=30, zorder=3,
                       label="design runs (observed)")
        ax.scatter([optimum[0]], [optimum[1]], marker="*", s=220, color="tab:red", edgecolors="k", zorder=4,
                   label=f"desirability optimum (D = {D:.3f})")
        by_name = {g.response: g for g in goals}
        for axis, name in enumerate(names):
            g = by_name.get(name)
            if g is None:
                continue
            for lim in (g.low, g.high):
                (ax.axvline if axis == 0 else ax.axhline)(lim, color="0.6", ls="--", lw=0.8, zorder=1)
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_title("Trade-off over the design box (dashed: desirability limits)", fontsize=10)
        ax.legend(fontsize=8, loc="best")
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
