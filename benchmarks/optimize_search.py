"""Cost against accuracy of the desirability search, on the paper's equations 3–4.

Three problems over the Table 6 box:

- ``plateau``: Design-Expert's default limits (Table 7 min/max). D = 1 on a small plateau; the reference
  answer is the plateau's tie-break point, the corner a2 = 0.3048, b2 = 0.3532, c2 = 0.1861 (a grid point,
  so the grid finds it exactly once it breaks ties the same way);
- ``importance``: minimise both with lower limits below anything reachable (Y1 14..35.11 N, Y2 11..21.24 g)
  and importance 5 on Y1, 1 on Y2: D < 1, optimum inside the a2 range (b2, c2 at their highs);
- ``max-min``: maximise Y1, minimise Y2 (default limits): optimum inside the b2 and c2 ranges.

The reference is the best of a 256-start search, printed beside the best point of a 201-level grid.

Methods, each with several seeds: brute-force grid (levels per axis), multi-start local search only (L-BFGS-B
from Latin-hypercube starts), differential evolution only (popsize x maxiter, polished), and the default
combined search. Accuracy is the distance to the reference in unit-cube coordinates (fraction of each factor's
range) and the shortfall in D; cost is function evaluations (each evaluates both models at one point) and
wall time. Prints a table and writes a chart.

    .venv/bin/python benchmarks/optimize_search.py [--seeds 5] [-o build/optimize_search/optimize_search.png]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from optimize.desirability import Desirability, default_goal  # noqa: E402
from optimize.search import grid_maximum, maximize  # noqa: E402
from tests.naive.optimize_paper import LOWER, UPPER, Y1_OBS, Y2_OBS, both  # noqa: E402

SPAN = UPPER - LOWER


CASES = ("plateau", "importance", "max-min")


def problem(name: str):
    if name == "plateau":
        goals = (default_goal("Y1", "min", Y1_OBS), default_goal("Y2", "min", Y2_OBS))
    elif name == "importance":
        goals = (default_goal("Y1", "min", Y1_OBS, limits=(14.0, 35.11), importance=5),
                 default_goal("Y2", "min", Y2_OBS, limits=(11.0, 21.24), importance=1))
    else:
        goals = (default_goal("Y1", "max", Y1_OBS), default_goal("Y2", "min", Y2_OBS))
    desir = Desirability(goals)
    return (lambda x: desir(both(x))), (lambda x: desir.extended(both(x)))


def run_method(f, t, method: str, param, seed: int):
    t0 = time.perf_counter()
    if method == "grid":
        x, v, _ = grid_maximum(f, LOWER, UPPER, param, tiebreak=t)
        evals = param ** 3
    else:
        kw = dict(tiebreak=t, seed=seed, plateau_samples=0)
        if method == "local":
            kw.update(grid_levels=0, n_starts=param, de=False)
        elif method == "de":
            kw.update(grid_levels=0, n_starts=0, de=True, de_popsize=param[0], de_maxiter=param[1])
        else:
            kw.update(n_starts=param)
        res = maximize(f, LOWER, UPPER, **kw)
        x, v, evals = res.best.x, res.best.value, res.n_evaluations
    return x, v, evals, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("-o", "--out", default="build/optimize_search/optimize_search.png")
    args = ap.parse_args()

    configs = [("grid", n) for n in (5, 11, 21, 41, 81)]
    configs += [("local", n) for n in (1, 2, 4, 8, 16, 32, 64)]
    configs += [("de", (p, m)) for p, m in ((5, 20), (5, 100), (15, 30), (15, 100), (15, 300), (30, 300))]
    configs += [("combined", n) for n in (8, 32)]

    results = {}
    for case in CASES:
        f, t = problem(case)
        ref = maximize(f, LOWER, UPPER, tiebreak=t, n_starts=256, seed=99, plateau_samples=0)
        gx, gv, _ = grid_maximum(f, LOWER, UPPER, 201, tiebreak=t)
        ref_x, ref_v = ref.best.x, ref.best.value
        print(f"\n{case}: 256-start reference D = {ref_v:.9f} at {np.round(ref_x, 6)}; "
              f"201-level grid D = {gv:.9f} at {np.round(gx, 6)}")
        print(f"{'method':>9} {'param':>10} {'evals':>8} {'time_s':>7} {'dist_med':>9} {'dist_max':>9} "
              f"{'dD_max':>9}")
        rows = []
        for method, param in configs:
            seeds = [0] if method == "grid" else range(args.seeds)
            d, gap, ev, tm = [], [], [], []
            for s in seeds:
                x, v, evals, dt = run_method(f, t, method, param, s)
                d.append(float(np.linalg.norm((x - ref_x) / SPAN)))
                gap.append(max(0.0, ref_v - v))
                ev.append(evals)
                tm.append(dt)
            row = (method, param, statistics.median(ev), statistics.median(tm), statistics.median(d), max(d),
                   max(gap))
            rows.append(row)
            label = param if not isinstance(param, tuple) else f"{param[0]}x{param[1]}"
            print(f"{method:>9} {label!s:>10} {row[2]:>8.0f} {row[3]:>7.3f} {row[4]:>9.2e} {row[5]:>9.2e} "
                  f"{row[6]:>9.2e}")
        results[case] = rows

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(CASES), figsize=(15, 4.4), dpi=110, sharey=True)
    styles = {"grid": ("s-", "tab:gray"), "local": ("o-", "tab:blue"), "de": ("^-", "tab:orange"),
              "combined": ("*", "tab:red")}
    for ax, (case, rows) in zip(axes, results.items(), strict=True):
        for method, (marker, color) in styles.items():
            pts = [(r[2], max(r[5], 1e-12)) for r in rows if r[0] == method]
            if pts:
                xs, ys = zip(*pts, strict=True)
                ax.loglog(xs, ys, marker, color=color, label=f"{method} (worst of seeds)", ms=8 if method ==
                          "combined" else 5)
        ax.set_title(f"{case}: distance to the reference optimum (0 drawn at 1e-12)", fontsize=9)
        ax.set_xlabel("function evaluations")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("distance (fraction of factor range)")
    axes[0].legend(fontsize=8)
    fig.suptitle("optimize search: cost vs accuracy on eqs. 3-4 (shared 2-core machine)", fontsize=10)
    fig.tight_layout()
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    fig.savefig(args.out)
    print(f"\nchart: {args.out}")


if __name__ == "__main__":
    main()
