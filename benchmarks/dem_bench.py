"""dem-run vs LIGGGHTS, side by side on the same beds: throughput, peak memory, JIT, profile.

    .venv/bin/python benchmarks/dem_bench.py --all            # everything, on a quiet machine
    .venv/bin/python benchmarks/dem_bench.py --scene bed20k --repeats 1 --steps 200   # a quick look

For each scene (bed20k, bed50k, bed20k-plain, clumps7k) and each repeat, back to back: dem-run with 1 and 2
threads (each in a fresh process, so its peak RSS is its own), then LIGGGHTS with 1 and 2 MPI processes on the
same bed. Medians over the repeats; ratio = dem-run / LIGGGHTS at the same thread/process count. The beds are
settled once by LIGGGHTS (cached in build/dem_bench/beds; not timed).

With --all (or --jit / --profile) also:
* JIT: bed20k --steps 1 in a fresh process with an empty numba cache (compile), then again with that cache
  (load): seconds from process start until the first step has been computed.
* profile: where a step of the settled 20k bed goes (neighbour check/rebuild, contact forces split into sphere
  pairs / walls / gather, integration, sphere positions, watch), with the cone tool in the bed for the mesh
  contacts; the cost of JKR over Hertz; the effect of a Morton (cell) order of the particles; the output cost.

Writes JSON and a markdown table (default build/dem_bench/results/); prints the table.
Timings on a machine shared with other jobs are only indicative: the script records the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

from beakplanter.errors import InputError, SimulationError  # noqa: E402
from dem_run import bench as B  # noqa: E402

FAILURES: dict = {}


def loadavg():
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def run_scene(name, threads, procs, repeats, steps, work, peer, relax=0):
    sc = B.get_scene(name)
    B.load_bed(sc, work)  # settle / insert once, untimed
    runs = []
    failures = FAILURES.setdefault(name, [])
    for rep in range(repeats):
        for t in threads:
            try:
                r = B.measure_dem_subprocess(name, t, steps=steps, work=work, relax=relax)
            except SimulationError as exc:  # recorded; the other cases still run
                print(f"  [{name} r{rep + 1}] dem-run  {t} thr : FAILED {exc}", flush=True)
                failures.append(dict(code="dem-run", n=t, repeat=rep, error=str(exc)))
                continue
            r["repeat"] = rep
            r["load"] = loadavg()
            runs.append(("dem-run", t, r))
            print(f"  [{name} r{rep + 1}] dem-run  {t} thr : {r['particle_steps_per_s']:.3g} p-steps/s, "
                  f"peak RSS {r['peak_rss_mb']:.0f} MB", flush=True)
        if peer:
            for p in procs:
                try:
                    pr = B.measure_peer(sc, p, work=work, steps=steps)
                except SimulationError as exc:
                    print(f"  [{name} r{rep + 1}] liggghts {p} proc: FAILED {exc}", flush=True)
                    failures.append(dict(code="liggghts", n=p, repeat=rep, error=str(exc)))
                    continue
                d = dict(particle_steps_per_s=pr.particle_steps_per_s, peak_rss_mb=pr.peak_rss_mb,
                         particles=pr.particles, steps=pr.steps, loop_s=pr.loop_s, log=pr.log, repeat=rep,
                         load=loadavg(), cpu_share=pr.cpu_share)
                runs.append(("liggghts", p, d))
                print(f"  [{name} r{rep + 1}] liggghts {p} proc: {pr.particle_steps_per_s:.3g} p-steps/s, "
                      f"peak RSS {pr.peak_rss_mb:.0f} MB", flush=True)
    return runs


def _share(r):
    """CPU share of a run (dem-run: timed loop, per thread; LIGGGHTS: whole rank lifetime, mean over ranks)."""
    if "detail" in r:
        return r["detail"]["extra"].get("cpu_share")
    return r.get("cpu_share")


def summarize(name, runs, threads, procs):
    out = {"scene": name}
    for code, counts in (("dem-run", threads), ("liggghts", procs)):
        for c in counts:
            sel = [r for k, n, r in runs if k == code and n == c]
            if not sel:
                continue
            rates = [r["particle_steps_per_s"] for r in sel]
            shares = [_share(r) for r in sel if _share(r)]
            out[f"{code}_{c}"] = {"particle_steps_per_s": statistics.median(rates), "min": min(rates),
                                  "max": max(rates), "runs": len(rates),
                                  "peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in sel),
                                  "particles": sel[0]["particles"],
                                  "cpu_share": statistics.median(shares) if shares else None}
            if code == "dem-run":
                out[f"{code}_{c}"]["state_mb"] = sel[0]["detail"]["state_mb"]
                out[f"{code}_{c}"]["baseline_rss_mb"] = sel[0]["detail"]["baseline_rss_mb"]
                out[f"{code}_{c}"]["bed_source"] = sel[0]["detail"]["bed_source"]
    for c in threads:
        a, b = out.get(f"dem-run_{c}"), out.get(f"liggghts_{c}")
        if a and b:
            out[f"ratio_{c}"] = a["particle_steps_per_s"] / b["particle_steps_per_s"]
            out[f"rss_ratio_{c}"] = a["peak_rss_mb"] / b["peak_rss_mb"]
            if a["cpu_share"] and b["cpu_share"]:
                # per CPU-second of the busy process: what contention from other jobs cannot distort as much
                out[f"cpu_ratio_{c}"] = (a["particle_steps_per_s"] / a["cpu_share"]) / (
                    b["particle_steps_per_s"] / b["cpu_share"])
    return out


def markdown(summaries, threads, procs, meta):
    lines = [f"dem-run vs LIGGGHTS, {meta['when']} on {meta['host']} ({meta['cpus']} CPUs), load at start "
             f"{meta['load_start']}; median of {meta['repeats']} (particle-steps per wall second of the timed loop)",
             ""]
    head = ["scene", "spheres"]
    head += [f"dem-run {t} thr" for t in threads] + [f"LIGGGHTS {p} proc" for p in procs]
    head += [f"ratio {t}" for t in threads] + [f"ratio {t} per CPU-s" for t in threads]
    head += [f"RSS dem-run {t} thr [MB]" for t in threads] + [f"RSS LIGGGHTS {p} proc [MB]" for p in procs]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for s in summaries:
        n = next((s[k]["particles"] for k in s if isinstance(s[k], dict) and "particles" in s[k]), "")
        row = [s["scene"], str(n)]
        for code, counts in (("dem-run", threads), ("liggghts", procs)):
            for c in counts:
                v = s.get(f"{code}_{c}")
                row.append(f"{v['particle_steps_per_s']:.3g}" if v else "-")
        for key in ("ratio", "cpu_ratio"):
            for t in threads:
                r = s.get(f"{key}_{t}")
                row.append(f"{r:.2f}" if r else "-")
        for code, counts in (("dem-run", threads), ("liggghts", procs)):
            for c in counts:
                v = s.get(f"{code}_{c}")
                row.append(f"{v['peak_rss_mb']:.0f}" if v else "-")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def jit_times(work):
    import shutil

    env = B._tmp_cache_env()
    try:
        cold = B.measure_dem_subprocess("bed20k", 1, steps=1, work=work, env=env)
        warm = B.measure_dem_subprocess("bed20k", 1, steps=1, work=work, env=env)
    finally:
        shutil.rmtree(env["NUMBA_CACHE_DIR"], ignore_errors=True)

    def pick(r):
        return {"first_step_s": r["detail"]["first_step_s"], "since_start_s": r["detail"]["extra"]["since_start_s"],
                "process_wall_s": r["process_wall_s"]}

    return {"cache_dir": env["NUMBA_CACHE_DIR"], "first_run": pick(cold), "cached_run": pick(warm)}


def profile(work, threads, steps):
    import numba

    sc = B.get_scene("bed20k")
    bed = B.load_bed(sc, work)
    out = {}
    for t in threads:
        numba.set_num_threads(t)
        out[f"bed_{t}thr"] = B.profile_engine(B.make_engine(sc, bed, t), steps)
        cbed, meshes = B.with_cone(bed)
        out[f"cone_{t}thr"] = B.profile_engine(B.make_engine(sc, cbed, t, meshes=meshes), steps)
        for order in ("as-given", "morton"):
            r = B.measure_dem(sc, t, steps, bed=bed, order=order)
            out[f"order_{order}_{t}thr"] = {"particle_steps_per_s": r.particle_steps_per_s,
                                            "per_cpu_s": r.particles * r.steps / r.extra["cpu_s"]}
    out["output"] = B.output_costs(B.make_engine(sc, bed, threads[-1]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--all", action="store_true", help="every scene, 3 repeats, JIT and profile")
    ap.add_argument("--scene", action="append", choices=sorted(B.SCENES), help="scene (repeatable)")
    ap.add_argument("--threads", default="1,2", help="dem-run thread counts [1,2]")
    ap.add_argument("--procs", default=None, help="LIGGGHTS process counts [same as --threads]")
    ap.add_argument("--repeats", type=int, default=None, help="repeats per case [3 with --all, else 1]")
    ap.add_argument("--steps", type=int, default=None, help="timed steps (default: each scene's, as the decks)")
    ap.add_argument("--no-peer", action="store_true", help="dem-run only")
    ap.add_argument("--relax", type=int, default=0,
                    help="untimed dem-run steps before timing (bed relaxing into JKR) [0: time from the peer's bed]")
    ap.add_argument("--jit", action="store_true", help="first-run vs cached-run JIT timing")
    ap.add_argument("--profile", action="store_true", help="profile the 20k bed")
    ap.add_argument("--profile-steps", type=int, default=400)
    ap.add_argument("--work", default=None, help="beds and logs [build/dem_bench]")
    ap.add_argument("--out-dir", default=None, help="results folder [build/dem_bench/results]")
    a = ap.parse_args(argv)
    threads = [int(x) for x in a.threads.split(",")]
    procs = [int(x) for x in (a.procs or a.threads).split(",")]
    scenes = list(B.BENCH_SCENES) if a.all else (a.scene or [])
    repeats = a.repeats or (3 if a.all else 1)
    work = B.work_dir(a.work)
    outdir = Path(a.out_dir or work / "results")
    outdir.mkdir(parents=True, exist_ok=True)
    peer = not a.no_peer and B.liggghts_available()
    if not peer and not a.no_peer:
        print("LIGGGHTS not found: dem-run only", file=sys.stderr)
    meta = dict(when=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), host=platform.node(),
                cpus=os.cpu_count(), load_start=loadavg(), repeats=repeats, threads=threads, procs=procs,
                steps=a.steps, relax=a.relax, argv=sys.argv, python=sys.version.split()[0])
    t_start = time.perf_counter()
    res = {"schema": "dem_run.bench_table/1", "meta": meta, "runs": {}, "summary": []}
    for name in scenes:
        print(f"{name}:", flush=True)
        try:
            runs = run_scene(name, threads, procs, repeats, a.steps, work, peer, a.relax)
        except InputError as exc:  # e.g. clumps7k without LIGGGHTS: the others still run
            print(f"  skipped: {exc}", flush=True)
            res.setdefault("skipped", {})[name] = str(exc)
            continue
        res["runs"][name] = [{"code": k, "n": n, **r} for k, n, r in runs]
        res["summary"].append(summarize(name, runs, threads, procs))
    if a.all or a.jit:
        print("JIT: first run (empty cache) and cached run of bed20k ...", flush=True)
        res["jit"] = jit_times(work)
        print(json.dumps(res["jit"], indent=1))
    if a.all or a.profile:
        print("profile of the settled 20k bed ...", flush=True)
        res["profile"] = profile(work, threads, a.profile_steps)
        print(json.dumps(res["profile"], indent=1))
    res["failures"] = {k: v for k, v in FAILURES.items() if v}
    meta["total_wall_s"] = time.perf_counter() - t_start
    meta["load_end"] = loadavg()
    stamp = time.strftime("%Y%m%dT%H%M%S")
    jpath = outdir / f"dem_bench_{stamp}.json"
    mpath = outdir / f"dem_bench_{stamp}.md"
    jpath.write_text(json.dumps(res, indent=1, default=float))
    md = markdown(res["summary"], threads, procs, meta) if res["summary"] else ""
    if "jit" in res:
        j = res["jit"]
        md += (f"\nJIT (bed20k, first step): empty cache {j['first_run']['since_start_s']:.1f} s after process "
               f"start (compile {j['first_run']['first_step_s']:.1f} s); cached "
               f"{j['cached_run']['since_start_s']:.1f} s (first step {j['cached_run']['first_step_s']:.2f} s)\n")
    mpath.write_text(md)
    print(md)
    print(f"wrote {jpath} and {mpath} ({meta['total_wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
