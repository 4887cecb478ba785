"""PNG charts: standardized Pareto chart (Fig. 7), residual diagnostics (Fig. 8), response surfaces (Fig. 9).

matplotlib is imported lazily with the Agg backend so the library works without a display.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy import stats

from beakplanter.atomic import atomic_path
from doe.formats import factor_label, response_label


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike) -> str:
    plt = _plt()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return str(path)


def pareto_chart(path: str | os.PathLike, results: list) -> str:
    """Bars of |standardized effect| per factor, largest on top, with the two-sided t limit (alpha)."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 3.6), squeeze=False)
    for ax, r in zip(axes[0], results, strict=True):
        order = r.ranked()[::-1]
        t = np.array([abs(r.t[f]) for f in order])
        standardized = bool(np.all(np.isfinite(t)))
        if not standardized:  # no error estimate: show the raw effects instead
            t = np.array([abs(r.effects[f]) for f in order])
        colors = ["#c0392b" if r.effects[f] > 0 else "#2c6fbb" for f in order]
        ax.barh(order, t, color=colors)
        if standardized:
            ax.axvline(r.t_crit, color="k", ls="--", lw=1)
            ax.text(r.t_crit, len(order) - 0.4, f" t = {r.t_crit:.3f}", va="top", fontsize=8)
        for i, f in enumerate(order):
            ax.text(t[i], i, f" {r.contribution_pct[f]:.2f} %", va="center", fontsize=8)
        ax.set_xlabel(("|standardized effect|" + (" (Lenth PSE)" if r.method == "lenth" else "")) if standardized
                      else "|effect| (no error estimate)")
        ax.set_title(f"{response_label(r.response)}  (red +, blue −)", fontsize=10)
        ax.set_xlim(0, max(t.max(), r.t_crit if standardized else 0.0) * 1.25 or 1.0)
        note = _screening_note(r, t, standardized)
        if note:
            ax.text(0.98, 0.02, note, transform=ax.transAxes, ha="right", va="bottom", fontsize=8, color="#a00000",
                    wrap=True, bbox=dict(boxstyle="round", fc="#fff3f3", ec="#a00000", lw=0.6))
    fig.suptitle("Standardized Pareto chart of main effects", fontsize=11)
    return _save(fig, path)


def _screening_note(r, bars: np.ndarray, standardized: bool) -> str:
    """The words a degenerate or non-significant screening response needs on its chart."""
    eff = np.array([abs(v) for v in r.effects.values()], dtype=float)
    if not np.any(eff > 0):
        return "every effect is zero:\nthe response did not vary"
    if np.ptp(eff) <= 1e-9 * eff.max():
        return "every factor has the same |effect|:\na degenerate response, no ranking"
    if standardized and not np.any(bars > r.t_crit):
        return "no effect is significant\n(none beyond the t limit)"
    return ""


def _model_note(fit) -> str:
    """A visible note for a model whose figures must not be read as evidence."""
    if fit.model == "constant" or len(fit.terms) <= 1:
        return "constant model: the response did not vary"
    p = ((fit.anova or {}).get("model") or {}).get("p")
    if p is not None and np.isfinite(p) and p >= fit.alpha:
        return f"model not significant (p = {p:.3f})"
    return ""


def _resid_for_plots(fit) -> tuple[np.ndarray, str]:
    if np.all(np.isfinite(fit.student_ext)):
        return fit.student_ext, "externally studentized residual"
    if np.all(np.isfinite(fit.student_int)):
        return fit.student_int, "internally studentized residual"
    return fit.residual, "residual"


def diagnostic_plots(folder: str | os.PathLike, fit) -> list[str]:
    """Normal probability of residuals, residuals vs predicted, Cook's distance per run."""
    plt = _plt()
    folder = Path(folder)
    stem = fit.response
    out = []
    r, label = _resid_for_plots(fit)
    n = len(r)

    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    order = np.argsort(r)
    q = stats.norm.ppf((np.arange(1, n + 1) - 0.375) / (n + 0.25))
    ax.plot(r[order], q, "o", color="#2c6fbb")
    q1, q3 = np.percentile(r, [25, 75])
    z1, z3 = stats.norm.ppf([0.25, 0.75])
    if q3 > q1:
        slope = (z3 - z1) / (q3 - q1)
        xs = np.array([r.min(), r.max()])
        ax.plot(xs, z1 + slope * (xs - q1), "r-", lw=1)
    lo_q, hi_q = q.min() - 0.3, q.max() + 0.3
    ticks = [t for t in (1, 5, 10, 20, 30, 50, 70, 80, 90, 95, 99) if lo_q < stats.norm.ppf(t / 100) < hi_q]
    ax.set_ylim(lo_q, hi_q)
    ax.set_yticks(stats.norm.ppf(np.array(ticks) / 100.0), [str(t) for t in ticks])
    ax.set_xlabel(label)
    ax.set_ylabel("normal % probability")
    ax.set_title(f"Normal plot of residuals: {response_label(stem)}", fontsize=10)
    out.append(_save(fig, folder / f"{stem}_normal_probability.png"))

    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    ax.plot(fit.fitted, r, "o", color="#2c6fbb")
    ax.axhline(0, color="k", lw=0.8)
    if label.startswith("externally") and fit.df_resid > 1:
        lim = stats.t.ppf(1 - 0.05 / (2 * n), fit.df_resid - 1)  # Bonferroni outlier limit, as Design-Expert
        for s in (-lim, lim):
            ax.axhline(s, color="r", ls="--", lw=1)
        beyond = np.abs(r) > lim
        if beyond.any():
            ax.plot(fit.fitted[beyond], r[beyond], "o", color="#c0392b", ms=8, mfc="none", mew=1.5)
            ax.text(0.02, 0.98, f"{int(beyond.sum())} run(s) beyond ±{lim:.2f}: check before trusting the model",
                    transform=ax.transAxes, va="top", fontsize=7, color="#a00000")
    for i, rid in enumerate(fit.run_ids):
        ax.annotate(rid, (fit.fitted[i], r[i]), fontsize=6, xytext=(2, 2), textcoords="offset points")
    ax.set_xlabel(f"predicted {response_label(stem)}")
    ax.set_ylabel(label)
    ax.set_title(f"Residuals vs predicted: {response_label(stem)}", fontsize=10)
    out.append(_save(fig, folder / f"{stem}_residuals_vs_predicted.png"))

    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    runs = np.arange(1, n + 1)
    cooks = np.nan_to_num(fit.cooks, nan=0.0)
    ax.vlines(runs, 0, cooks, color="#2c6fbb")
    ax.plot(runs, cooks, "o", color="#2c6fbb")
    ax.axhline(1.0, color="r", ls="--", lw=1, label="1")
    ax.axhline(4.0 / n, color="orange", ls=":", lw=1, label=f"4/n = {4.0 / n:.3f}")
    ax.set_xticks(runs, fit.run_ids, rotation=90, fontsize=6)
    ax.set_ylabel("Cook's distance")
    ax.legend(fontsize=8)
    ax.set_xlabel("design run")
    ax.set_title(f"Cook's distance: {response_label(stem)}", fontsize=10)
    out.append(_save(fig, folder / f"{stem}_cooks_distance.png"))
    return out


def surface_plots(folder: str | os.PathLike, fit) -> list[str]:
    """A 3-D surface with its contour map for every factor pair, other factors at their centre."""
    from doe.surface import factor_pairs, surface

    plt = _plt()
    folder = Path(folder)
    model = fit.response_model()
    out = []
    pts = fit.coded
    for a, b in factor_pairs(fit.names):
        s = surface(model, a, b)
        X, Y = np.meshgrid(s.x, s.y)
        fig = plt.figure(figsize=(10.5, 4.4))
        fig.subplots_adjust(wspace=0.35)
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        ax.plot_surface(X, Y, s.z, cmap="viridis", linewidth=0, antialiased=True, alpha=0.75)
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.set_zlabel(response_label(fit.response), labelpad=8)
        ia, ib = fit.names.index(a), fit.names.index(b)
        at_centre = np.all(np.delete(pts, [ia, ib], axis=1) == 0, axis=1)
        real = np.column_stack([
            (lo + hi) / 2 + pts[:, j] * (hi - lo) / 2 for j, (lo, hi) in enumerate(fit.factors.values())])
        # the design runs on this plane, at their observed values
        ax.scatter(real[at_centre, ia], real[at_centre, ib], np.asarray(fit.observed)[at_centre], color="#c0392b",
                   edgecolors="k", s=22, depthshade=False, label="design runs (observed)")
        ax.legend(fontsize=7, loc="upper left")
        ax2 = fig.add_subplot(1, 2, 2)
        cs = ax2.contourf(X, Y, s.z, levels=14, cmap="viridis")
        if np.ptp(s.z) > 0:
            lines = ax2.contour(X, Y, s.z, levels=7, colors="k", linewidths=0.5)
            ax2.clabel(lines, fmt="%.3g", fontsize=7)
        fig.colorbar(cs, ax=ax2, label=response_label(fit.response))
        ax2.plot(real[at_centre, ia], real[at_centre, ib], "wo", mec="k", ms=5, label="design runs")
        ax2.legend(fontsize=7, loc="upper right")
        ax2.set_xlabel(factor_label(a))
        ax2.set_ylabel(factor_label(b))
        held = ", ".join(f"{k} = {v:.4g}" for k, v in s.held.items())
        fig.suptitle(f"{response_label(fit.response)} ({fit.model} model) over {a}, {b}"
                     + (f"; {held}" if held else ""), fontsize=10)
        note = _model_note(fit)
        if note:
            fig.text(0.5, 0.01, "Note: " + note, ha="center", fontsize=9, color="#a00000")
        out.append(_save(fig, folder / f"{fit.response}_surface_{a}_{b}.png"))
    return out
