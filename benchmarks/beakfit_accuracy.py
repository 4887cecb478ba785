"""Accuracy of photo -> contour -> fit on synthetic photos with exact ground truth, and where it breaks.

Grid: S1-S4 x roll {0, 20, 40, 60}° x scale {0.5, 1.0, 1.5} (beak length 200/400/600 px before the
fit-to-frame shrink) x noise/blur {low 3/0.7, mid 10/1.2, high 25/2.0}; facing alternates. Stress set:
cluttered backgrounds (6 blobs as dark as the bird; 12 paler blobs), a twig, JPEG q60, heavy blur 3 px,
an asymmetric mandible (m = 0.8), roll 70° and 80°.

Per photo, against ``expected_fit`` (the gauss2 fit of the exact normalised curve): median and max
|Δparameter| over a1..c2, max |f_fit - f_expected| on [0, 1] ("curve error"), tip/base error [px], axis
error [°]. Targets: median parameter error <= 0.01 and curve error <= 0.02. Both the default
pipeline and the plain one (no sub-pixel edge, no tip repair) run on every photo.

    .venv/bin/python benchmarks/beakfit_accuracy.py [--quick] [-o benchmarks/out/beakfit_accuracy.png]
        [--rows build/beakfit_accuracy/rows.json]

Writes the chart (``-o``) and one JSON row per photo and pipeline (``--rows``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from beakfit import contour, gauss, synth  # noqa: E402
from beakfit.formats import TABLE1  # noqa: E402
from beakplanter.errors import BeakplanterError  # noqa: E402

LEVELS = {"low": (3.0, 0.7), "mid": (10.0, 1.2), "high": (25.0, 2.0)}


def evaluate(spec: synth.SynthSpec, plain: bool = False) -> dict:
    s = synth.render(spec)
    tr = s.truth
    row = {"curve": spec.name, "roll": spec.roll_deg, "scale": spec.scale, "scale_actual": round(tr["scale"], 3),
           "noise": tr["noise"],
           "blur": tr["blur"], "seed": spec.seed}
    t0 = time.perf_counter()
    try:
        ex = contour.extract(s.image, subpixel=not plain, tip_repair=not plain)
        fit = gauss.fit_gauss(ex.contour.x_norm, ex.contour.y_norm, 2)
        if not fit:
            raise BeakplanterError(fit.message)
    except BeakplanterError as exc:
        row.update(ok=False, error=str(exc)[:120])
        return row
    row["seconds"] = time.perf_counter() - t0
    e = np.array(tr["expected_params"])
    dp = np.abs(fit.params - e)
    axis_err = float(np.degrees(np.arccos(min(1.0, abs(float(ex.axis @ np.array(tr["axis"])))))))
    row.update(ok=True, dp_median=float(np.median(dp)), dp_max=float(dp.max()),
               curve_err=gauss.max_curve_diff(fit.params, e), tip_err=float(np.linalg.norm(ex.tip_px - tr["tip_px"])),
               base_err=float(np.linalg.norm(ex.base_px - tr["base_px"])), axis_err=axis_err, r2=fit.r2,
               warnings=len(ex.warnings))
    row["pass"] = row["dp_median"] <= 0.01 and row["curve_err"] <= 0.02
    return row


def specs(quick: bool):
    rolls = [0.0, 20.0, 40.0, 60.0]
    scales = [0.5, 1.0, 1.5]
    levels = list(LEVELS)
    if quick:
        rolls, scales, levels = [0.0, 40.0], [0.5, 1.5], ["low", "high"]
    k = 0
    for name, roll, scale, lev in itertools.product(TABLE1, rolls, scales, levels):
        noise, blur = LEVELS[lev]
        k += 1
        yield "grid", lev, synth.SynthSpec(TABLE1[name], name=name, seed=1000 + k, roll_deg=roll, scale=scale,
                                           noise=noise, blur=blur, facing="left" if k % 2 else "right")
    stress = [("clutter 6", dict(clutter=6)), ("clutter 12 pale", dict(clutter=12, clutter_contrast=0.6)),
              ("twig", dict(twig=True)), ("jpeg 60", dict(jpeg=60)), ("blur 3", dict(blur=3.0)),
              ("mandible 0.8", dict(mandible=0.8)), ("roll 70", dict(roll_deg=70.0)),
              ("roll 80", dict(roll_deg=80.0))]
    if quick:
        stress = stress[:2]
    for label, kw in stress:
        for name in TABLE1:
            k += 1
            base = dict(roll_deg=10.0, noise=10.0, blur=1.2, scale=1.0)
            base.update(kw)
            yield "stress", label, synth.SynthSpec(TABLE1[name], name=name, seed=2000 + k, **base)


def summarise(rows, key):
    out = {}
    for r in rows:
        out.setdefault(r[key], []).append(r)
    lines = {}
    for k, rs in out.items():
        good = [r for r in rs if r["ok"]]
        lines[k] = {
            "n": len(rs), "failed": len(rs) - len(good), "pass": sum(r.get("pass", False) for r in rs),
            "dp_median": float(np.median([r["dp_median"] for r in good])) if good else None,
            "curve_err_median": float(np.median([r["curve_err"] for r in good])) if good else None,
            "curve_err_max": float(np.max([r["curve_err"] for r in good])) if good else None,
            "tip_err_median": float(np.median([r["tip_err"] for r in good])) if good else None,
            "axis_err_median": float(np.median([r["axis_err"] for r in good])) if good else None,
        }
    return lines


def fmt(v, p=4):
    return "   -   " if v is None else f"{v:.{p}f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 32+8 photo subset")
    ap.add_argument("-o", "--out", default="benchmarks/out/beakfit_accuracy.png")
    ap.add_argument("--rows", default="build/beakfit_accuracy/rows.json", help="one JSON row per photo and pipeline")
    args = ap.parse_args(argv)
    rows = []
    t0 = time.perf_counter()
    for group, label, spec in specs(args.quick):
        for plain in (False, True):
            r = evaluate(spec, plain)
            r.update(group=group, label=label, variant="plain" if plain else "default")
            rows.append(r)
    print(f"{len(rows) // 2} photos in {time.perf_counter() - t0:.0f} s")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows_path = Path(args.rows)
    rows_path.parent.mkdir(parents=True, exist_ok=True)
    rows_path.write_text(json.dumps(rows, indent=1))

    for variant in ("default", "plain"):
        vr = [r for r in rows if r["variant"] == variant]
        grid = [r for r in vr if r["group"] == "grid"]
        good = [r for r in grid if r["ok"]]
        print(f"\n== {variant}: grid {len(grid)} photos, {sum(r.get('pass', False) for r in grid)} meet both targets, "
              f"{len(grid) - len(good)} failed to extract")
        if good:
            dpm = [r["dp_median"] for r in good]
            ce = [r["curve_err"] for r in good]
            print(f"   median |Δp| median {np.median(dpm):.4f} p95 {np.percentile(dpm, 95):.4f}; "
                  f"curve error median {np.median(ce):.4f} p95 {np.percentile(ce, 95):.4f} max {np.max(ce):.4f}")
        for key in ("curve", "roll", "scale", "label"):
            print(f"   by {key}:  n fail pass | med|Δp|  curve med  curve max  tip px  axis °")
            for k, s in sorted(summarise(grid, key).items(), key=lambda kv: str(kv[0])):
                print(f"     {str(k):>8s} {s['n']:3d} {s['failed']:4d} {s['pass']:4d} | {fmt(s['dp_median'])}  "
                      f"{fmt(s['curve_err_median'])}     {fmt(s['curve_err_max'])}   {fmt(s['tip_err_median'], 1)}"
                      f"  {fmt(s['axis_err_median'], 2)}")
        print("   stress:")
        for k, s in summarise([r for r in vr if r["group"] == "stress"], "label").items():
            print(f"     {k:>16s} {s['n']:3d} {s['failed']:4d} {s['pass']:4d} | {fmt(s['dp_median'])}  "
                  f"{fmt(s['curve_err_median'])}     {fmt(s['curve_err_max'])}")
        for r in vr:
            if not r["ok"]:
                print(f"     FAILED {r['group']}/{r['label']} {r['curve']} roll {r['roll']} scale {r['scale']}: "
                      f"{r['error']}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(14, 3.6), sharey=True)
    for ax, key in zip(axes, ("roll", "scale", "label", "curve"), strict=True):
        for variant, colour, dx in (("default", "C0", -0.12), ("plain", "C3", 0.12)):
            grid = [r for r in rows if r["variant"] == variant and r["group"] == "grid" and r["ok"]]
            keys = sorted({r[key] for r in grid}, key=str)
            for i, k in enumerate(keys):
                ys = [r["curve_err"] for r in grid if r[key] == k]
                ax.scatter(np.full(len(ys), i + dx), ys, s=8, color=colour, alpha=0.6,
                           label=variant if i == 0 else None)
            ax.set_xticks(range(len(keys)), [str(k) for k in keys])
        ax.axhline(0.02, color="k", lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_xlabel({"roll": "roll [°]", "scale": "scale", "label": "noise/blur", "curve": "bird"}[key])
    axes[0].set_ylabel("max |f_fit - f_expected| on [0,1]")
    axes[0].legend(fontsize=8)
    fig.suptitle("beakfit accuracy on synthetic photos (dashed: 0.02 target)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
