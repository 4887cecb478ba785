"""How many replicates: standard errors of the PB effects and BBD coefficients against CPU cost, per particle scale.

Inputs are recorded measurements, not new runs:

- the replicate scatter of the peak resistance at the ``default`` scale (s = 2): the base run, two planter offsets on
  the same bed and one new bed, for the conventional and the biomimetic planter (``benchmarks/out/dem_fidelity.json``,
  rows ``base``, ``rep_offset_*``, ``rep_bed_1``; docs/dem_fidelity.md). The pooled within-planter sd is sigma; the
  two planters of one replicate share its bed and offset, so the sd of their difference gives the correlation rho
  that common random numbers (one offset per block) exploit: a difference within a block has variance
  2 sigma^2 (1 - rho) instead of 2 sigma^2;
- the CPU seconds of one penetration per particle scale (same file, ``cg_*`` rows and the base), and of the
  ``paper`` preset (s = 1: 1,092 s of compute with the current kernels, README);
- the wall time of ``make`` on this 2-core machine, idle: 11.5 min for K = 1 (35 penetrations of ~26 s wall each,
  README), from which the fixed part (venv, numba compile, bed, fits, report) is taken.

Only s = 2 has a measured scatter. For the other scales sigma is scaled in proportion to s (the number of clumps in
contact with the planter grows as 1/s^2, so a relative scatter of the peak ~ s); those curves are marked as scaled.

Standard errors for K blocks with common random numbers (block effects removed): a PB main effect (12 K runs)
2 sigma sqrt((1 - rho) / (12 K)); a linear BBD coefficient (3 factors, 17 runs, each factor at +-1 in 8 of them)
sigma sqrt((1 - rho) / (8 K)). Without common random numbers (an independent offset per run) drop (1 - rho).

    python benchmarks/doe_replicates.py [--json benchmarks/out/dem_fidelity.json] [-o benchmarks/out/doe_replicates.png]

Writes the chart and ``benchmarks/out/doe_replicates.json``; prints the table and the ``make`` wall-time estimates.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: recorded figures (README, "The workflow (make)")
PAPER_PEN_CPU_S = 1092.0
MAKE_WALL_K1_MIN = 11.5
MAKE_RUNS_K1 = 35
RUN_WALL_S = 26.0
CORES = 2
DESIGN_RUNS = 12 + 17  # PB + BBD per block
COMPARE_RUNS = 6  # conventional, S1-S4, optimum (once each)
VERIFY_RUNS = 2  # optimum and conventional, once per block when K > 1


def measured(doc: dict) -> dict:
    rows = [r for r in doc["rows"] if r["group"] in ("base", "replicate") and r["coarse_grain"] == 2.0]
    reps = sorted({r["config"] for r in rows})
    peak = {(r["config"], r["planter"]): float(r["peak_resistance_N"]) for r in rows}
    planters = sorted({r["planter"] for r in rows})
    table = np.array([[peak[(c, p)] for p in planters] for c in reps])  # replicate x planter
    n = table.shape[0]
    pooled_var = float(np.mean(table.var(axis=0, ddof=1)))
    diff_var = float(np.var(table[:, 0] - table[:, 1], ddof=1))
    rho = 1.0 - diff_var / (2.0 * pooled_var)
    cpu = {}
    for r in doc["rows"]:
        if r["group"] in ("base", "size") and r["bin_mm"] == 160.0:
            cpu.setdefault(float(r["coarse_grain"]), []).append(float(r["pen_cpu_s"]))
    cpu = {s: float(np.mean(v)) for s, v in cpu.items()}
    cpu[1.0] = PAPER_PEN_CPU_S
    return {"sigma_N": math.sqrt(pooled_var), "rho": rho, "replicates": n, "df": planters.__len__() * (n - 1),
            "diff_sd_N": math.sqrt(diff_var), "mean_peak_N": float(table.mean()), "pen_cpu_s": cpu,
            "replicate_configs": reps, "planters": planters}


def standard_errors(sigma: float, rho: float, k: int, crn: bool = True) -> tuple[float, float]:
    f = (1.0 - rho) if crn else 1.0
    return 2.0 * sigma * math.sqrt(f / (12 * k)), sigma * math.sqrt(f / (8 * k))


def make_wall_min(k: int, cores: int = CORES) -> float:
    """Wall minutes of ``make REPLICATES=K`` at ``default``: the fixed part measured at K = 1 plus the runs."""
    fixed = MAKE_WALL_K1_MIN - MAKE_RUNS_K1 * RUN_WALL_S / CORES / 60.0
    runs = DESIGN_RUNS * k + COMPARE_RUNS + (VERIFY_RUNS * k if k > 1 else 0)
    if cores <= CORES:
        return fixed + runs * RUN_WALL_S / cores / 60.0
    # on many cores the runs of a stage go in waves: PB, then BBD, then the comparison and verification runs
    waves = math.ceil(12 * k / cores) + math.ceil(17 * k / cores) + math.ceil((runs - DESIGN_RUNS * k) / cores)
    return fixed + waves * RUN_WALL_S / 60.0


def chart(m: dict, path: Path, ks=range(1, 9)) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharex=True)
    colours = {1.0: "C3", 1.5: "C1", 2.0: "C0"}
    for ax, which, label in ((axes[0], 0, "PB main effect"), (axes[1], 1, "BBD linear coefficient")):
        for s, col in colours.items():
            sigma = m["sigma_N"] * s / 2.0
            cost = [DESIGN_RUNS * k * m["pen_cpu_s"][s] / 3600.0 for k in ks]
            se = [standard_errors(sigma, m["rho"], k)[which] for k in ks]
            ax.plot(cost, se, "o-" if s == 2.0 else "o--", color=col, mfc=col if s == 2.0 else "white",
                    label=f"s = {s:g}" + (" (measured scatter)" if s == 2.0 else " (scatter scaled ~ s)"))
            for k, x, y in zip(ks, cost, se, strict=False):
                if k in (1, 3, 8):
                    ax.annotate(f"K={k}", (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7, color=col)
        se0 = [standard_errors(m["sigma_N"], m["rho"], k, crn=False)[which] for k in ks]
        ax.plot([DESIGN_RUNS * k * m["pen_cpu_s"][2.0] / 3600.0 for k in ks], se0, ":", color="C0",
                label="s = 2, independent offsets")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("CPU hours of the PB + BBD runs (one core)")
        ax.set_ylabel(f"standard error of a {label} [N]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Peak resistance: sigma = {m['sigma_N']:.1f} N at s = 2 ({m['replicates']} replicates x 2 planters), "
                 f"common-offset correlation rho = {m['rho']:.2f}", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "out" / "dem_fidelity.json")
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "benchmarks" / "out" / "doe_replicates.png")
    a = ap.parse_args(argv)
    if not a.json.exists():
        print(f"doe_replicates: {a.json} is missing; run benchmarks/dem_fidelity.py first", file=sys.stderr)
        return 1
    m = measured(json.loads(a.json.read_text()))
    rows = []
    print(f"sigma = {m['sigma_N']:.2f} N (pooled, {m['df']} df), rho = {m['rho']:.2f}, "
          f"sd of a paired difference {m['diff_sd_N']:.2f} N; CPU s per penetration: "
          + ", ".join(f"s={s:g}: {v:.0f}" for s, v in sorted(m["pen_cpu_s"].items())))
    print(f"{'s':>4} {'K':>2} {'CPU h (PB+BBD)':>15} {'SE PB effect [N]':>17} {'SE BBD coef [N]':>16} "
          f"{'no CRN: PB / BBD':>17}")
    for s in (1.0, 1.5, 2.0):
        sigma = m["sigma_N"] * s / 2.0
        for k in (1, 2, 3, 4, 6, 8):
            pb, bb = standard_errors(sigma, m["rho"], k)
            pb0, bb0 = standard_errors(sigma, m["rho"], k, crn=False)
            cost = DESIGN_RUNS * k * m["pen_cpu_s"][s] / 3600.0
            rows.append({"s": s, "K": k, "cpu_h": cost, "se_pb_effect_N": pb, "se_bbd_coef_N": bb,
                         "se_pb_effect_independent_N": pb0, "se_bbd_coef_independent_N": bb0,
                         "scatter": "measured" if s == 2.0 else "scaled"})
            print(f"{s:4g} {k:2d} {cost:15.2f} {pb:17.2f} {bb:16.2f} {pb0:8.2f} / {bb0:5.2f}")
    walls = {k: {"cores_2": make_wall_min(k), "cores_16": make_wall_min(k, 16)} for k in range(1, 9)}
    print("make at default, estimated wall minutes: "
          + "; ".join(f"K={k}: {v['cores_2']:.1f} (2 cores), {v['cores_16']:.1f} (-j16)" for k, v in walls.items()))
    out = ROOT / "benchmarks" / "out" / "doe_replicates.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"measured": m, "rows": rows, "make_wall_min": walls}, indent=1))
    print(f"wrote {chart(m, a.out)} and {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
