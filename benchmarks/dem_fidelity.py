"""Fidelity study of the soil-bin experiment (issue 6): how much model each choice needs.

Varies one choice at a time around a base scene (the ``default`` preset unless ``--base``) and, for the
conventional planter and the paper's optimum (a2 = 0.30, b2 = 0.35, c2 = 0.19 with a1, b1, c1 at the PB centre),
records peak resistance, adhered mass (contact) and wall time. Errors are relative to the finest configuration run
(``--reference``, default: the smallest coarse_grain), the replicate spread (offset seeds on the same bed) is the
noise floor. Writes a CSV table, a markdown table and an error-against-cost PNG with the Pareto front marked.

    python benchmarks/dem_fidelity.py --out build/fidelity            # the full list (long)
    python benchmarks/dem_fidelity.py --out build/fidelity --only base,dt_0.1,cg_4 --planters conventional

Beds are reused between configurations that share them (same bed key); runs already in OUT are not redone, so the
study can be extended or resumed. Timings are wall-clock seconds on whatever machine runs it (record which).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

PB_CENTRE = dict(a1=(0.9486 + 0.9894) / 2, b1=(0.8856 + 0.9900) / 2, c1=(0.3577 + 0.4189) / 2)
OPTIMUM = dict(a2=0.30, b2=0.35, c2=0.19)

# name -> (scene overrides, planter-mesh max edge [mm], offset seed or None)
VARIANTS = {
    "base": ([], 10.0, None),
    "rep_offset_1": ([], 10.0, 1),
    "rep_offset_2": ([], 10.0, 2),
    "rep_bed_seed_1": (["@seed=1"], 10.0, None),
    "dt_0.1": (["solver.dt_fraction=0.1"], 10.0, None),
    "dt_0.4": (["solver.dt_fraction=0.4"], 10.0, None),
    "verlet": (["solver.integrator=verlet"], 10.0, None),
    "cg_2": (["particles.coarse_grain=2.0", "@count_scale=3.375"], 10.0, None),
    "cg_4": (["particles.coarse_grain=4.0", "@count_scale=0.421875"], 10.0, None),
    "bin_220": (["bin.length_mm=220.0", "bin.width_mm=220.0", "@count_scale=0.617"], 10.0, None),
    "half_model": (["bin.half_model=true", "@count_scale=0.5"], 10.0, None),
    "mesh_5": ([], 5.0, None),
    "mesh_20": ([], 20.0, None),
    "friction_thornton": (["solver.friction_limit=thornton"], 10.0, None),
    "friction_hertz": (["solver.friction_limit=hertz"], 10.0, None),
    "hertz_mindlin": (["solver.contact=hertz-mindlin"], 10.0, None),
}


def sh(*args, log=None):
    t0 = time.perf_counter()
    r = subprocess.run(list(args), capture_output=True, text=True)
    if log is not None:
        log.write(" ".join(args) + f"\n  rc={r.returncode} {time.perf_counter() - t0:.1f} s\n{r.stderr}")
        log.flush()
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed: {r.stderr.strip()}")
    return time.perf_counter() - t0


def scene_overrides(base: str, items: list[str]) -> tuple[list[str], int]:
    """Split a variant's overrides into --set strings and a seed (scaling the particle count if asked)."""
    from dem_run import scene as sc

    seed = 0
    sets = []
    count = sc.load(base).particles.count
    for it in items:
        if it.startswith("@seed="):
            seed = int(it.split("=")[1])
        elif it.startswith("@count_scale="):
            count = int(round(count * float(it.split("=")[1])))
            sets.append(f"particles.count={count}")
        else:
            sets.append(it)
    return sets, seed


def planter(out: Path, which: str, max_edge: float, log) -> Path:
    stl = out / f"planter_{which}_e{max_edge:g}.stl"
    if not stl.exists():
        if which == "conventional":
            sh("planter-mesh", "--conventional", "--max-edge", f"{max_edge:g}", "-o", str(stl), log=log)
        else:
            p = {**PB_CENTRE, **OPTIMUM}
            params = ",".join(f"{p[k]:.6g}" for k in ("a1", "b1", "c1", "a2", "b2", "c2"))
            sh("planter-mesh", "--params", params, "--max-edge", f"{max_edge:g}", "-o", str(stl), log=log)
    return stl


def run_variant(out: Path, base: str, name: str, planters: list[str], log) -> list[dict]:
    items, edge, offset = VARIANTS[name]
    sets, seed = scene_overrides(base, items)
    setargs = sum([["--set", s] for s in sets], [])
    from dem_run import bed as bd
    from dem_run import scene as sc

    key = bd.bed_key(sc.load(base, sets), seed)[:12]
    bed = out / f"bed_{key}.h5"
    t_bed = 0.0
    if not bed.exists():
        t_bed = sh("dem-run", "-q", "bed", base, "-o", str(bed), "--seed", str(seed), *setargs, log=log)
    rows = []
    for which in planters:
        stl = planter(out, which, edge, log)
        run = out / f"run_{name}_{which}.h5"
        met = out / f"metrics_{name}_{which}.json"
        if not met.exists():
            extra = ["--seed", str(offset), "--offset-seed"] if offset is not None else []
            sh("dem-run", "-q", "penetrate", str(bed), str(stl), "-o", str(run), "--run-id", f"{name}_{which}",
               *extra, log=log)
            sh("dem-run", "-q", "metrics", str(run), "-o", str(met), log=log)
        m = json.loads(met.read_text())
        rows.append(dict(variant=name, planter=which, peak_resistance_N=m["peak_resistance_N"],
                         depth_at_peak_mm=m["depth_at_peak_mm"], adhered_contact_g=m["adhered_mass_g"]["contact"],
                         adhered_layer_g=m["adhered_mass_g"]["layer"],
                         adhered_cluster_g=m["adhered_mass_g"]["cluster"],
                         peak_smoothed_N=m["peak_resistance_smoothed_N"], wall_time_s=m["wall_time_s"],
                         bed_time_s=t_bed, n_particles=m["n_particles"], dt_s=m["dt_s"],
                         particle_steps_per_s=m["particle_steps_per_s"], bed_density=m["bed_bulk_density_kg_m3"],
                         coordination=m["bed_coordination_number"]))
    return rows


def errors(rows: list[dict], reference: str) -> None:
    ref = {r["planter"]: r for r in rows if r["variant"] == reference}
    for r in rows:
        f = ref.get(r["planter"])
        if f is None:
            r["peak_error"] = r["adhered_error"] = float("nan")
            continue
        r["peak_error"] = abs(r["peak_resistance_N"] - f["peak_resistance_N"]) / max(f["peak_resistance_N"], 1e-9)
        r["adhered_error"] = abs(r["adhered_contact_g"] - f["adhered_contact_g"]) / max(f["adhered_contact_g"], 1e-9)


def chart(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 4.5))
    pts = [(r["wall_time_s"], max(r["peak_error"], r["adhered_error"]), f"{r['variant']}/{r['planter'][:4]}")
           for r in rows if np.isfinite(r.get("peak_error", np.nan))]
    for c, e, lab in pts:
        ax.plot(c, 100 * e, "o", color="C0")
        ax.annotate(lab, (c, 100 * e), fontsize=6, xytext=(3, 2), textcoords="offset points")
    front = []
    for c, e, _ in sorted(pts):
        if not front or e < front[-1][1]:
            front.append((c, e))
    if front:
        ax.plot([p[0] for p in front], [100 * p[1] for p in front], "-", color="C3", label="Pareto front")
    ax.set_xscale("log")
    ax.set_xlabel("penetration wall time [s] (shared 2-core machine)")
    ax.set_ylabel("max(peak, adhered-mass) error vs reference [%]")
    ax.axhline(10, color="0.5", ls="--", lw=0.7, label="10 %")
    ax.legend(fontsize=8)
    ax.set_title("dem-run fidelity: error against cost", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--base", default="default")
    ap.add_argument("--only", default=None, help="comma-separated variant names (default: all)")
    ap.add_argument("--planters", default="conventional,optimum")
    ap.add_argument("--reference", default=None, help="variant the errors are measured against")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    names = list(VARIANTS) if a.only is None else a.only.split(",")
    planters = a.planters.split(",")
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".numba_cache"))
    rows = []
    with open(a.out / "log.txt", "a") as log:
        for n in names:
            try:
                rows += run_variant(a.out, a.base, n, planters, log)
            except RuntimeError as exc:
                print(f"{n}: FAILED {exc}", file=sys.stderr)
                rows.append(dict(variant=n, planter="-", failed=str(exc)))
    ok = [r for r in rows if "failed" not in r]
    ref = a.reference or ("cg_2" if any(r["variant"] == "cg_2" for r in ok) else "base")
    errors(ok, ref)
    cols = ["variant", "planter", "peak_resistance_N", "depth_at_peak_mm", "adhered_contact_g", "adhered_layer_g",
            "adhered_cluster_g", "peak_smoothed_N", "wall_time_s", "bed_time_s", "n_particles", "dt_s",
            "particle_steps_per_s", "bed_density", "coordination", "peak_error", "adhered_error"]
    with open(a.out / "fidelity.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(ok)
    lines = [f"reference: {ref}", "", "| variant | planter | peak [N] | depth [mm] | adhered contact [g] | "
             "wall [s] | particles | peak err | adhered err |", "|---|---|---|---|---|---|---|---|---|"]
    for r in ok:
        lines.append(f"| {r['variant']} | {r['planter']} | {r['peak_resistance_N']:.2f} | "
                     f"{r['depth_at_peak_mm']:.1f} | {r['adhered_contact_g']:.2f} | {r['wall_time_s']:.1f} | "
                     f"{r['n_particles']} | {100 * r['peak_error']:.1f} % | {100 * r['adhered_error']:.1f} % |")
    for r in rows:
        if "failed" in r:
            lines.append(f"| {r['variant']} | failed: {r['failed'][:80]} |")
    (a.out / "fidelity.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if ok:
        chart(ok, a.out / "fidelity.png")


if __name__ == "__main__":
    main()
