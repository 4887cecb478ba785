"""planter-mesh speed and size: one design at the default resolution, and triangles/time against --max-edge.

Prints the figures and writes benchmarks/out/planter_mesh_max_edge.png. Run:
    .venv/bin/python benchmarks/planter_mesh_speed.py [--repeat 5] [--png PATH]
Times are wall-clock on whatever machine runs it (medians of --repeat runs); the library figure is the
in-process call (analyse + mesh + valves + checks + STL bytes), the CLI figure adds Python start-up and
imports (one process per run).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from planter_mesh.formats import params_sha256, stl_bytes, stl_header  # noqa: E402
from planter_mesh.mesh import Resolution, make_planter  # noqa: E402
from planter_mesh.profile import Geometry, Profile  # noqa: E402

DESIGNS = {
    "S1": (0.9851, 0.9078, 0.4116, 0.30348, 0.2880, 0.1851),
    "S2": (0.9894, 0.9900, 0.3577, 0.3574, 0.3532, 0.1847),
    "S3": (0.9722, 0.9272, 0.3673, 0.4918, 0.3462, 0.1861),
    "S4": (0.9486, 0.8856, 0.4189, 0.3559, 0.2378, 0.1322),
    "optimum": (0.969, 0.9378, 0.3883, 0.3048, 0.3532, 0.1861),
}
EDGES = (3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0)


def one(profile, res):
    t0 = time.perf_counter()
    p = make_planter(profile, Geometry(), res)
    stl_bytes(p.body.vertices, p.body.faces, stl_header(params_sha256(profile, Geometry(), res)))
    return time.perf_counter() - t0, p


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--png", default=str(HERE / "out" / "planter_mesh_max_edge.png"))
    args = ap.parse_args()
    profiles = {k: Profile.from_flat(v, k) for k, v in DESIGNS.items()}
    profiles["conventional"] = Profile.cone()
    one(profiles["S1"], Resolution.make())  # warm-up (imports, first-call overheads)

    print("design        triangles  mass_kg   library_s  cli_s")
    exe = Path(sys.executable).with_name("planter-mesh")
    for name, prof in profiles.items():
        times = []
        for _ in range(args.repeat):
            dt, p = one(prof, Resolution.make())
            times.append(dt)
        with tempfile.TemporaryDirectory() as tmp:
            argv = ["--conventional"] if prof.conventional else ["--params", ",".join(map(str, DESIGNS[name]))]
            t0 = time.perf_counter()
            subprocess.run([str(exe), *argv, "-o", f"{tmp}/p.stl"], check=True)
            cli = time.perf_counter() - t0
        print(f"{name:12s}  {p.body.n_triangles:9d}  {p.mass_kg:.4f}   {statistics.median(times):.3f}      {cli:.2f}")

    rows = []
    for e in (None, *EDGES):
        res = Resolution.make(max_edge_mm=e)
        times = []
        for _ in range(max(1, args.repeat // 2)):
            dt, p = one(profiles["optimum"], res)
            times.append(dt)
        rows.append((e, p.body.n_triangles, statistics.median(times), p.mass_kg, p.wall_thickness_mm["mesh_min"]))
    print("\noptimum vs --max-edge\nmax_edge_mm  triangles  time_s  mass_kg  faceted_wall_min_mm")
    for e, n, dt, m, w in rows:
        print(f"{'default' if e is None else e:>11}  {n:9d}  {dt:.3f}   {m:.4f}   {w:.3f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=100)
    xs = [r[0] for r in rows[1:]]
    ax.plot(xs, [r[1] for r in rows[1:]], "o-", color="tab:blue", label="triangles (--max-edge)")
    ax.axhline(rows[0][1], color="tab:blue", ls="--", lw=0.8, label="triangles, default (0.154 mm / 10°)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(xs, [f"{x:g}" for x in xs])
    ax.minorticks_off()
    ax.set_xlabel("--max-edge [mm]")
    ax.set_ylabel("triangles")
    ax2 = ax.twinx()
    ax2.plot(xs, [r[2] * 1e3 for r in rows[1:]], "s-", color="tab:red", label="time (--max-edge)")
    ax2.axhline(rows[0][2] * 1e3, color="tab:red", ls="--", lw=0.8, label="time, default")
    ax2.set_ylabel("time per design [ms]")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper right")
    ax.set_title("planter-mesh, optimum design (library call, shared 2-core machine)", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.png)
    print(f"\nchart: {args.png}")


if __name__ == "__main__":
    main()
