"""dem-run throughput against particle count (5k-200k) and against threads, as a PNG.

    .venv/bin/python benchmarks/dem_scaling.py                  # 5k..200k at 1 and 2 threads, chart + JSON
    .venv/bin/python benchmarks/dem_scaling.py --sizes 5000,20000 --budget 2e6   # quick look

Every size is cut from or tiled out of the settled 20k LIGGGHTS bed (``dem_run.bench.scaled_bed``), so all points
are settled beds of the same packing and contact law (EDEM JKR + rolling friction, Table 3, dt 6.47855e-5 s, skin
1.5 mm). Each point times about ``--budget`` particle-steps after one untimed step and reports particle-steps per
wall second and per CPU second (the latter is the better figure on a machine shared with other jobs), and the
cost per particle-step in ns. The target: cost per particle-step flat within 30 % over 5k-200k.

Where LIGGGHTS is installed, each size is also run by LIGGGHTS at the same process counts (``--no-peer`` skips
it): the same spheres, walls, materials and time step, read from a data file (``bench_data.in``, sjkr + cdt as in
the bed decks, 100 untimed steps, then as many timed steps as dem-run's point), so the chart shows what this
machine's caches do to a compiled peer on the same beds.

Writes the results as ``--out-dir``/dem_scaling_<stamp>.json (default ``build/dem_scaling``) and the chart to
``--png`` (default ``benchmarks/out/dem_scaling.png``, the one docs/dem_performance.md shows); the settled bed is
``dem-run bench``'s, cached in its work folder (``--work``, ``DEM_BENCH_WORK``, default ``build/dem_bench``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

import dataclasses  # noqa: E402

from dem_run import bench as B  # noqa: E402


def point(base, bed, n, threads, budget):
    import numba

    b = B.scaled_bed(bed, n)
    sc = dataclasses.replace(base, name=f"bed{n}", count=b.n_spheres, box=b.box)
    steps = int(max(20, min(2000, budget / b.n_spheres)))
    numba.set_num_threads(threads)
    r = B.measure_dem(sc, threads, steps, bed=b)
    cpu = r.extra["cpu_s"]
    return dict(n=b.n_spheres, threads=r.threads, steps=steps, wall_s=r.wall_s,
                particle_steps_per_s=r.particle_steps_per_s,
                per_cpu_s=b.n_spheres * steps / cpu if cpu > 0 else None,
                ns_per_particle_step=1e9 * r.wall_s / (b.n_spheres * steps),
                cpu_ns_per_particle_step=1e9 * cpu / (b.n_spheres * steps), state_mb=r.state_mb,
                threading_layer=r.extra.get("threading_layer"),
                source=b.source, load=list(os.getloadavg()))


def peer_point(bed, n, procs, steps):
    b = B.scaled_bed(bed, n)
    r = B.measure_peer_bed(b, procs, steps)
    return dict(n=r.particles, processes=r.processes, steps=r.steps, loop_s=r.loop_s,
                particle_steps_per_s=r.particle_steps_per_s,
                ns_per_particle_step=1e9 * r.loop_s / (r.particles * r.steps), peak_rss_mb=r.peak_rss_mb,
                cpu_share=r.cpu_share, log=r.log, load=list(os.getloadavg()))


def chart(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(14, 4.2))
    for t in sorted({p["threads"] for p in res["size"]}):
        pts = sorted((p for p in res["size"] if p["threads"] == t), key=lambda p: p["n"])
        n = [p["n"] for p in pts]
        a1.plot(n, [p["particle_steps_per_s"] for p in pts], "o-", label=f"{t} thread(s), wall")
        a1.plot(n, [p["per_cpu_s"] for p in pts], "x--", label=f"{t} thread(s), per CPU-s")
        a2.plot(n, [p["ns_per_particle_step"] for p in pts], "o-", label=f"{t} thread(s), wall")
        a2.plot(n, [p["cpu_ns_per_particle_step"] for p in pts], "x--", label=f"{t} thread(s), CPU")
    for t in sorted({p["processes"] for p in res.get("peer", [])}):
        pts = sorted((p for p in res["peer"] if p["processes"] == t), key=lambda p: p["n"])
        n = [p["n"] for p in pts]
        a1.plot(n, [p["particle_steps_per_s"] for p in pts], "s:", color="grey" if t == 1 else "k",
                label=f"LIGGGHTS {t} process(es)")
        a2.plot(n, [p["ns_per_particle_step"] for p in pts], "s:", color="grey" if t == 1 else "k",
                label=f"LIGGGHTS {t} process(es), wall")
    for a in (a1, a2):
        a.set_xscale("log")
        a.set_xlabel("spheres")
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    a1.set_ylabel("particle-steps / s")
    a2.set_ylabel("ns per particle-step")
    a2.set_ylim(bottom=0)
    th = sorted(res["threads"], key=lambda p: p["threads"])
    if th:
        a3.plot([p["threads"] for p in th], [p["particle_steps_per_s"] for p in th], "o-", label="measured")
        t1 = th[0]["particle_steps_per_s"] / th[0]["threads"]
        a3.plot([p["threads"] for p in th], [t1 * p["threads"] for p in th], "k:", label="linear")
        a3.set_xlabel("threads")
        a3.set_ylabel(f"particle-steps / s ({th[0]['n']} spheres)")
        a3.legend(fontsize=7)
        a3.grid(alpha=0.3)
    m = res["meta"]
    fig.suptitle(f"dem-run settled-bed throughput (EDEM JKR + rolling; LIGGGHTS sjkr + cdt), {m['when']}, "
                 f"{m['cpus']} CPUs, load {m['load_start'][0]:.1f} at start", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="5000,10000,20000,40000,80000,140000,200000")
    ap.add_argument("--threads", default="1,2", help="thread counts for the size sweep")
    ap.add_argument("--thread-sweep", default=None, help="threads for the 20k sweep [1..cpu count]")
    ap.add_argument("--budget", type=float, default=1.2e7, help="particle-steps per point")
    ap.add_argument("--work", default=None, help="beds and logs [$DEM_BENCH_WORK or build/dem_bench]")
    ap.add_argument("--out-dir", type=Path, default=ROOT / "build" / "dem_scaling",
                    help="results JSON [build/dem_scaling]")
    ap.add_argument("--png", type=Path, default=ROOT / "benchmarks" / "out" / "dem_scaling.png",
                    help="the chart [benchmarks/out/dem_scaling.png]")
    ap.add_argument("--no-peer", action="store_true", help="skip the LIGGGHTS points")
    a = ap.parse_args(argv)
    work = B.work_dir(a.work)
    outdir = a.out_dir
    outdir.mkdir(parents=True, exist_ok=True)
    base = B.SCENES["bed20k"]
    bed = B.load_bed(base, work)
    sizes = [int(float(x)) for x in a.sizes.split(",")]
    threads = [int(x) for x in a.threads.split(",")]
    sweep = [int(x) for x in a.thread_sweep.split(",")] if a.thread_sweep else list(range(1, (os.cpu_count() or 1) + 1))
    res = {"schema": "dem_run.scaling/1", "meta": dict(when=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                                                        cpus=os.cpu_count(), load_start=list(os.getloadavg()),
                                                        bed_source=bed.source, budget=a.budget),
           "size": [], "threads": [], "peer": []}
    peer = not a.no_peer and B.liggghts_available()
    t0 = time.perf_counter()
    for n in sizes:
        for t in threads:
            p = point(base, bed, n, t, a.budget)
            res["size"].append(p)
            print(f"n={p['n']:7d} threads={p['threads']} steps={p['steps']:5d}: {p['particle_steps_per_s']:.3g} "
                  f"p-steps/s ({p['ns_per_particle_step']:.0f} ns wall, {p['cpu_ns_per_particle_step']:.0f} ns CPU "
                  f"per particle-step)", flush=True)
            if peer:
                q = peer_point(bed, n, t, p["steps"])
                res["peer"].append(q)
                print(f"    LIGGGHTS {q['processes']} process(es): {q['particle_steps_per_s']:.3g} p-steps/s "
                      f"({q['ns_per_particle_step']:.0f} ns per particle-step); dem-run / LIGGGHTS "
                      f"{p['particle_steps_per_s'] / q['particle_steps_per_s']:.2f}", flush=True)
    for t in sweep:
        p = next((q for q in res["size"] if q["n"] == 20000 and q["threads"] == t), None)
        res["threads"].append(p or point(base, bed, 20000, t, a.budget))
    for t in threads:
        c = [p["cpu_ns_per_particle_step"] for p in res["size"] if p["threads"] == t]
        w = [p["ns_per_particle_step"] for p in res["size"] if p["threads"] == t]
        res.setdefault("flatness", {})[f"{t}thr"] = {"cpu_max_over_min": max(c) / min(c),
                                                     "wall_max_over_min": max(w) / min(w)}
        print(f"{t} thread(s): cost per particle-step max/min = {max(c) / min(c):.2f} (CPU), "
              f"{max(w) / min(w):.2f} (wall); target <= 1.30")
        pw = [p["ns_per_particle_step"] for p in res["peer"] if p["processes"] == t]
        if pw:
            res["flatness"][f"liggghts_{t}proc"] = {"wall_max_over_min": max(pw) / min(pw)}
            print(f"  LIGGGHTS {t} process(es): max/min = {max(pw) / min(pw):.2f} (wall)")
    res["meta"]["wall_s"] = time.perf_counter() - t0
    stamp = time.strftime("%Y%m%dT%H%M%S")
    (outdir / f"dem_scaling_{stamp}.json").write_text(json.dumps(res, indent=1))
    png = a.png
    png.parent.mkdir(parents=True, exist_ok=True)
    chart(res, png)
    print(f"wrote {png} ({res['meta']['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
