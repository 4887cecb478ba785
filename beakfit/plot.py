"""Charts of a fit (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def fit_plot(x, y, fit, path, title: str = "") -> None:
    """Data, fitted curve and its terms (top) and residuals (bottom), saved as a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = np.linspace(min(0.0, float(np.min(x))), max(1.0, float(np.max(x))), 400)
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(6, 5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.plot(x, y, "k.", ms=4, label=f"contour ({len(x)} pts)")
    ax.plot(xs, fit(xs), "C3-", lw=1.5, label=f"fit  R²={fit.r2:.4f}  RMSE={fit.rmse:.4f}")
    for i, t in enumerate(fit.terms, start=1):
        ax.plot(xs, t.a * np.exp(-(((xs - t.b) / t.c) ** 2)), "--", lw=1,
                label=f"term {i}: a={t.a:.3f} b={t.b:.3f} c={t.c:.3f}")
    ax.set_ylabel("y* = y / (y_max − y_min)  (dimensionless)")
    ax.legend(fontsize=7, loc="lower right")
    name = Path(title).stem if title else ""  # a beak's contour file names the beak
    ax.set_title((f"beak {name}: " if name else "") + f"normalised profile and its {len(fit.terms)}-term "
                 f"Gaussian fit (eq. 2)", fontsize=9)
    axr.axhline(0, color="0.6", lw=0.8)
    axr.plot(x, np.asarray(y) - fit(np.asarray(x)), "k.", ms=3)
    axr.set_xlabel("x* = (x − x_min) / (x_max − x_min), tip at 0  (dimensionless)")
    axr.set_ylabel("residual y* − fit")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
