"""The Pareto-front chart: the trade-off, the desirability optimum, the design runs and the limits."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from beakplanter.atomic import atomic_path
from doe.formats import response_label


def plot_front(path: str | os.PathLike, names: Sequence[str], front_y: np.ndarray, front_d: np.ndarray,
               optimum: Sequence[float], observed: Sequence[np.ndarray], D: float, goals=(),
               cloud: np.ndarray | None = None) -> None:
    """Left: the whole response range (design runs, reachable set, limits); right: a zoom on the front."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), dpi=110)
    try:
        obs0, obs1 = (np.asarray(o, dtype=float) for o in observed)
        by_name = {g.response: g for g in goals}
        negative = [False, False]
        for n, ax in enumerate(axes):
            if cloud is not None and len(cloud):
                ax.scatter(cloud[:, 0], cloud[:, 1], s=2, color="0.85", zorder=1, label="reachable (model, sampled)")
            sc = ax.scatter(front_y[:, 0], front_y[:, 1], c=front_d, cmap="viridis", vmin=0, vmax=1, s=14,
                            zorder=3, label="Pareto front (model)")
            ax.plot(front_y[:, 0], front_y[:, 1], color="0.4", lw=0.8, zorder=2)
            if obs0.size and obs0.size == obs1.size:
                ax.scatter(obs0, obs1, facecolors="none", edgecolors="tab:blue", s=30, zorder=3,
                           label="design runs (observed)")
            ax.scatter([optimum[0]], [optimum[1]], marker="*", s=220, color="tab:red", edgecolors="k", zorder=4,
                       label=f"desirability optimum (D = {D:.3f})")
            for axis, name in enumerate(names):
                g = by_name.get(name)
                if g is not None:
                    for lim in (g.low, g.high):
                        (ax.axvline if axis == 0 else ax.axhline)(lim, color="0.5", ls="--", lw=0.8, zorder=1)
            ax.set_xlabel(response_label(names[0]))
            ax.set_ylabel(response_label(names[1]))
            if n == 1:
                lo, hi = front_y.min(axis=0), front_y.max(axis=0)
                pad = np.maximum(0.15 * (hi - lo), 0.02 * np.maximum(np.abs(hi), 1e-9))
                # Keep the near limit of each response in view: it decides where D reaches 1.
                for axis, name in enumerate(names):
                    g = by_name.get(name)
                    if g is not None:
                        hi[axis] = max(hi[axis], g.low)
                ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
                ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
                ax.set_title("zoom on the front (dashed: desirability limits)", fontsize=10)
                fig.colorbar(sc, ax=ax, label="overall desirability D")
            else:
                ax.set_title("trade-off over the design box", fontsize=10)
                ax.legend(fontsize=7, loc="upper left")
            # a resistance or a mass cannot be negative: where the model predicts one, it is not shown
            for axis, obs in enumerate((obs0, obs1)):
                lim = ax.get_xlim if axis == 0 else ax.get_ylim
                setter = ax.set_xlim if axis == 0 else ax.set_ylim
                if obs.size and np.nanmin(obs) >= 0 and lim()[0] < 0:
                    setter(0.0, max(lim()[1], 1e-12))
                    negative[axis] = True
        below = [response_label(names[a]) for a in (0, 1) if negative[a] and (
            (cloud is not None and len(cloud) and np.nanmin(cloud[:, a]) < 0) or np.nanmin(front_y[:, a]) < 0)]
        if below:
            fig.text(0.5, 0.005, "Note: the model predicts negative values of " + " and ".join(below)
                     + " over part of the design box (physically impossible; cut off at 0)", ha="center",
                     fontsize=8, color="#a00000")
        fig.tight_layout(rect=(0, 0.03, 1, 1))
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
