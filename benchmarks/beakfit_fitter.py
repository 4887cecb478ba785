"""Success rate of a naive single-start ``curve_fit`` against the robust multi-start fitter.

Data: for each Table 1 bird, the exact eq. 2 curve at 100 equally spaced x* plus white noise of
s.d. 0.005 and 0.02 (one fixed noise draw per case). The reference optimum is the fit started at the
truth. A result is a *success* when, after canonical ordering, its curve is within 1e-3 of the
reference's on [0, 1] (max |Δf|), and *success as labelled* when the raw, un-reordered parameters are also
within 0.01 of the reference in the Table 1 order (term 1 = base side) and all coefficients are admissible.

Methods:
- ``naive LM``: ``scipy.optimize.curve_fit`` (LM, unbounded) from one start drawn U(0,1)^6, the default
  of MATLAB's custom models;
- ``naive TRF c>=0``: the same start, TRF with MATLAB's gauss2 bounds (c >= 0 only);
- ``bounded TRF 1 start``: one random start in our box (a >= 0, c >= 0.02, b in [-0.5, 1.5]), canonically
  reordered (so "as labelled" only tests admissibility);
- ``robust, random only``: :func:`beakfit.gauss.fit_gauss` with K random starts and no deterministic ones;
- ``robust default``: :func:`beakfit.gauss.fit_gauss` as ``beakfit fit`` runs it (seeded).

    .venv/bin/python benchmarks/beakfit_fitter.py [--trials 100] [-o benchmarks/out/beakfit_fitter.png]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit, least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from beakfit import gauss  # noqa: E402
from beakfit.formats import TABLE1  # noqa: E402

X = np.linspace(0, 1, 100)


def f2(x, a1, b1, c1, a2, b2, c2):
    return gauss.model(x, np.array([a1, b1, c1, a2, b2, c2]))


def classify(p_raw, p_ref, box, y_scale):
    if p_raw is None or not np.all(np.isfinite(p_raw)):
        return False, False
    q = gauss.canonical(p_raw)
    same = gauss.max_curve_diff(q, p_ref) < 1e-3
    labelled = same and np.max(np.abs(np.asarray(p_raw) - p_ref)) < 0.01 and gauss.admissible(q, box, y_scale) == ""
    return bool(same), bool(labelled)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100, help="random starts per case for the single-start methods")
    ap.add_argument("--robust-trials", type=int, default=20, help="seeds per case for the robust fitter")
    ap.add_argument("-o", "--out", default="benchmarks/out/beakfit_fitter.png")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    methods = ["naive LM", "naive TRF c>=0", "bounded TRF 1 start", "robust, 4 random", "robust, 12 random",
               "robust default"]
    tally = {m: [0, 0, 0] for m in methods}  # same, labelled, n
    times = {m: [] for m in methods}
    for i, p in enumerate(TABLE1.values()):
        p = np.array(p)
        for j, sd in enumerate((0.005, 0.02)):
            y = gauss.model(X, p) + np.random.default_rng(10 * i + j).normal(0, sd, X.size)
            box = gauss._box(X, y, 2, 0.02)
            ref = gauss.canonical(least_squares(lambda q, y=y: gauss.model(X, q) - y, p,
                                                jac=lambda q: gauss.jacobian(X, q), method="lm", xtol=1e-12,
                                                ftol=1e-12).x)
            for _ in range(args.trials):
                p0 = rng.uniform(0, 1, 6)
                for m in methods[:3]:
                    t0 = time.perf_counter()
                    with warnings.catch_warnings(), np.errstate(all="ignore"):
                        warnings.simplefilter("ignore", OptimizeWarning)
                        warnings.simplefilter("ignore", RuntimeWarning)
                        try:
                            if m == "naive LM":
                                q, _ = curve_fit(f2, X, y, p0=p0, maxfev=2000)
                            elif m == "naive TRF c>=0":
                                lo = [-np.inf, -np.inf, 0, -np.inf, -np.inf, 0]
                                q, _ = curve_fit(f2, X, y, p0=p0, bounds=(lo, np.inf), method="trf", max_nfev=2000)
                            else:
                                q = gauss.fit_once(X, y, np.clip(p0, box.lo + 1e-9, box.hi - 1e-9), "trf", box).p
                                q = q if np.all(np.isfinite(q)) else None  # canonical: labels judge admissibility
                        except (RuntimeError, ValueError):
                            q = None
                    times[m].append(time.perf_counter() - t0)
                    same, lab = classify(q, ref, box, float(np.max(np.abs(y))))
                    tally[m][0] += same
                    tally[m][1] += lab
                    tally[m][2] += 1
            for k in range(args.robust_trials):
                for m, kw in (("robust, 4 random", dict(n_random=4, deterministic=False, agree=0)),
                              ("robust, 12 random", dict(n_random=12, deterministic=False, agree=0)),
                              ("robust default", {})):
                    t0 = time.perf_counter()
                    res = gauss.fit_gauss(X, y, 2, rng=k, **kw)
                    times[m].append(time.perf_counter() - t0)
                    q = res.params if res else None
                    same, lab = classify(q, ref, box, float(np.max(np.abs(y))))
                    tally[m][0] += same
                    tally[m][1] += lab
                    tally[m][2] += 1
    rows = []
    print(f"{'method':24s} {'success':>8s} {'as labelled':>12s} {'fits':>6s} {'median ms':>10s}")
    for m in methods:
        same, lab, n = tally[m]
        ms = 1e3 * float(np.median(times[m]))
        rows.append({"method": m, "success": same / n, "labelled": lab / n, "n": n, "median_ms": ms})
        print(f"{m:24s} {100 * same / n:7.1f}% {100 * lab / n:11.1f}% {n:6d} {ms:10.2f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(rows, indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    yy = np.arange(len(rows))
    ax.barh(yy - 0.2, [100 * r["success"] for r in rows], 0.4, label="same optimum (any term order)")
    ax.barh(yy + 0.2, [100 * r["labelled"] for r in rows], 0.4, label="same optimum, canonical labels, admissible")
    ax.set_yticks(yy, [f"{r['method']}  ({r['median_ms']:.1f} ms)" for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("success rate [%]  (Table 1 curves + noise 0.005/0.02, random starts U(0,1)^6)")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_xlim(0, 100)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
