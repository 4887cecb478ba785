"""Speed against accuracy of the choices that matter in beakfit, and the end-to-end time per photo.

Photos: S1-S4 x ``--seeds`` synthetic 1200x800 renders (roll, scale, noise, blur drawn from the seed).
Single-threaded (OpenCV and BLAS pinned to one thread), so times are per core.

1. Extraction: ``--downscale`` 1, 1.5, 2, 3 and the plain pipeline (no sub-pixel edge, no tip repair):
   median extraction time and curve error (max |f_fit - f_expected| on [0,1], default fit).
2. Fit method and multi-start budget on the extracted contours: trf/dogbox/lm x (random starts, agree):
   median time per fit, median curve error, and the fraction reaching the best SSE found by any setting.
3. Number of terms 1-4: time, RMSE, AIC, BIC and the error of the fitted curve against the exact
   normalised profile g; which count BIC, AIC and the RMSE rule (fewest terms with rmse <= 0.01) choose.
4. End to end (read PNG, extract, fit) per photo.

    .venv/bin/python benchmarks/beakfit_speed.py [--seeds 3] [-o benchmarks/out/beakfit_speed.png]
        [--work build/beakfit_speed]

Writes the chart (``-o``) and its figures as JSON beside it; the rendered photos go to ``--work``/photos.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from beakfit import contour, gauss, synth  # noqa: E402
from beakfit.formats import TABLE1  # noqa: E402

cv2.setNumThreads(1)


def timed(fn, *a, repeat=1, **kw):
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*a, **kw)
        dt = time.perf_counter() - t0
        best = dt if best is None else min(best, dt)
    return out, best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("-o", "--out", default="benchmarks/out/beakfit_speed.png")
    ap.add_argument("--work", default="build/beakfit_speed", help="folder for the rendered photos")
    args = ap.parse_args(argv)
    photos = []
    tmp = Path(args.work) / "photos"
    tmp.mkdir(parents=True, exist_ok=True)
    for name in TABLE1:
        for seed in range(args.seeds):
            s = synth.render(synth.SynthSpec(TABLE1[name], name=name, seed=500 + seed))
            path = tmp / f"{name}_{seed}.png"
            cv2.imwrite(str(path), s.image)
            photos.append((path, s.truth))
    print(f"{len(photos)} photos (1200x800), single-threaded")
    results = {"extraction": [], "fit": [], "terms": [], "end_to_end": {}}

    # 1. extraction
    contours = {}
    for label, kw in (("downscale 1", dict(downscale=1.0)), ("downscale 1.5", dict(downscale=1.5)),
                      ("downscale 2", dict(downscale=2.0)), ("downscale 3", dict(downscale=3.0)),
                      ("plain", dict(subpixel=False, tip_repair=False))):
        ts, errs, fails = [], [], 0
        for path, tr in photos:
            img = cv2.imread(str(path))
            try:
                ex, dt = timed(contour.extract, img, repeat=2, **kw)
            except Exception:  # noqa: BLE001 - a failed extraction is a data point here
                fails += 1
                continue
            ts.append(dt)
            fit = gauss.fit_gauss(ex.contour.x_norm, ex.contour.y_norm, 2)
            errs.append(gauss.max_curve_diff(fit.params, np.array(tr["expected_params"])) if fit else np.nan)
            if label == "downscale 1":
                contours[path] = (ex.contour, tr)
        row = {"label": label, "ms": 1e3 * float(np.median(ts)), "curve_err": float(np.nanmedian(errs)),
               "curve_err_max": float(np.nanmax(errs)), "failed": fails}
        results["extraction"].append(row)
        print(f"extract {label:14s} {row['ms']:7.1f} ms  curve err median {row['curve_err']:.4f} "
              f"max {row['curve_err_max']:.4f}  failed {fails}")

    # 2. fit method x budget
    best_sse = {}
    settings = []
    for method in ("trf", "dogbox", "lm"):
        for n_random, agree in ((0, 3), (8, 3), (24, 3), (24, 0), (64, 0)):
            settings.append((method, n_random, agree))
    raw = {}
    for st in settings:
        method, n_random, agree = st
        for path, (c, _tr) in contours.items():
            fit, dt = timed(gauss.fit_gauss, c.x_norm, c.y_norm, 2, method=method, n_random=n_random, agree=agree)
            sse = fit.sse if fit else np.inf
            raw[(st, path)] = (fit, dt, sse)
            best_sse[path] = min(best_sse.get(path, np.inf), sse)
    for st in settings:
        method, n_random, agree = st
        ts, errs, hit = [], [], 0
        for path, (_c, tr) in contours.items():
            fit, dt, sse = raw[(st, path)]
            ts.append(dt)
            errs.append(gauss.max_curve_diff(fit.params, np.array(tr["expected_params"])) if fit else np.nan)
            hit += sse <= best_sse[path] * (1 + 1e-6) + 1e-12
        label = f"{method} +{n_random} random" + (" all" if agree == 0 else f" agree {agree}")
        row = {"label": label, "method": method, "n_random": n_random, "agree": agree,
               "ms": 1e3 * float(np.median(ts)), "curve_err": float(np.nanmedian(errs)),
               "best_rate": hit / len(contours)}
        results["fit"].append(row)
        print(f"fit {label:28s} {row['ms']:7.1f} ms  curve err {row['curve_err']:.4f}  "
              f"best SSE reached {100 * row['best_rate']:.0f}%")

    # 3. number of terms
    picks = {"bic": [], "aic": [], "rmse": []}
    for n in range(1, 5):
        ts, rmse, aic, bic, gerr, fails = [], [], [], [], [], 0
        for c, tr in contours.values():
            fit, dt = timed(gauss.fit_gauss, c.x_norm, c.y_norm, n)
            ts.append(dt)
            if not fit:
                fails += 1
                continue
            xs = np.linspace(0, 1, 401)
            g, _, _ = synth.profile(tr["params"], xs)
            rmse.append(fit.rmse)
            aic.append(fit.aic)
            bic.append(fit.bic)
            gerr.append(float(np.max(np.abs(fit(xs) - g))))
        row = {"n_terms": n, "ms": 1e3 * float(np.median(ts)), "rmse": float(np.median(rmse)) if rmse else None,
               "aic": float(np.median(aic)) if aic else None, "bic": float(np.median(bic)) if bic else None,
               "err_vs_g": float(np.median(gerr)) if gerr else None, "failed": fails}
        results["terms"].append(row)
        print(f"terms {n}: {row['ms']:7.1f} ms  rmse {row['rmse'] or float('nan'):.4f}  "
              f"BIC {row['bic'] or float('nan'):8.1f}  AIC {row['aic'] or float('nan'):8.1f}  "
              f"max|f - g| {row['err_vs_g'] or float('nan'):.4f}  failed {fails}")
    for c, _tr in contours.values():
        for crit in picks:
            sel = gauss.select_terms(c.x_norm, c.y_norm, 4, crit)
            picks[crit].append(sel.best.n_terms if sel else 0)
    results["picks"] = {k: {str(n): v.count(n) for n in range(0, 5)} for k, v in picks.items()}
    print("term count chosen:", results["picks"])

    # 4. end to end
    e2e = []
    for path, _ in photos:
        def once(path=path):
            ex = contour.extract(cv2.imread(str(path)))
            return gauss.fit_gauss(ex.contour.x_norm, ex.contour.y_norm, 2)

        _, dt = timed(once, repeat=3)
        e2e.append(dt)
    results["end_to_end"] = {"median_s": float(np.median(e2e)), "max_s": float(np.max(e2e)), "n": len(e2e)}
    print(f"end to end per photo (read + contour + fit, best of 3): median {np.median(e2e):.3f} s, "
          f"max {np.max(e2e):.3f} s")

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(results, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(15, 4.2))
    for r in results["extraction"]:
        a1.scatter(r["ms"], r["curve_err"], color="C0")
        a1.annotate(r["label"], (r["ms"], r["curve_err"]), fontsize=7)
    a1.set_xlabel("extraction time per photo [ms]")
    a1.set_ylabel("median curve error")
    a1.set_yscale("log")
    a1.axhline(0.02, color="k", ls="--", lw=0.8)
    a1.set_title("image down-scaling / refinement", fontsize=9)
    colours = {"trf": "C0", "dogbox": "C1", "lm": "C2"}
    for r in results["fit"]:
        a2.scatter(r["ms"], 100 * r["best_rate"], color=colours[r["method"]],
                   label=r["method"] if r["n_random"] == 0 else None)
        a2.annotate(f"+{r['n_random']}{'' if r['agree'] else ' all'}", (r["ms"], 100 * r["best_rate"]), fontsize=7)
    a2.set_xscale("log")
    a2.set_xlabel("fit time per contour [ms]")
    a2.set_ylabel("reached the best SSE [%]")
    a2.set_title("fit method x random starts (agree=3 early stop unless 'all')", fontsize=9)
    a2.legend(fontsize=7)
    ns = [r["n_terms"] for r in results["terms"] if r["rmse"] is not None]
    a3.plot(ns, [r["rmse"] for r in results["terms"] if r["rmse"] is not None], "o-", label="RMSE")
    a3.plot(ns, [r["err_vs_g"] for r in results["terms"] if r["rmse"] is not None], "s-", label="max|f - g| (truth)")
    a3.set_yscale("log")
    a3.set_xlabel("number of Gaussian terms")
    a3.set_xticks(ns)
    ax_b = a3.twinx()
    ax_b.plot(ns, [r["bic"] for r in results["terms"] if r["rmse"] is not None], "k^--", label="BIC (median)")
    ax_b.set_ylabel("BIC")
    a3.legend(fontsize=7, loc="upper center")
    ax_b.legend(fontsize=7, loc="upper right")
    a3.set_title(f"terms; BIC picks {results['picks']['bic']}", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
