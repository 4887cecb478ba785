"""Sleeping bodies, speed against error, paired: the same bed and planter offset with sleeping off and on.

    .venv/bin/python benchmarks/dem_sleep_study.py [--preset default] [--bed-set KEY=VALUE ...] [--name NAME]
        [--planters conventional optimum] [--offsets r1 r2] [--settings off perturbed default medium loose]
        [--threads 1] [--work build/dem_sleep_study] [--json benchmarks/out/dem_sleep_study_NAME.json]
        [--chart benchmarks/out/dem_sleep_study_NAME.png]

Builds the preset's bed once (``dem-run bed``, with the ``--bed-set`` overrides: e.g. the paper's 280 mm bin), the
conventional planter (``planter-mesh --conventional``) and the paper's optimum (``planter-mesh --params`` with
a2, b2, c2 = 0.3048, 0.3532, 0.1861 and the centre of Table 2 for a1, b1, c1, docs/planter_mesh.md), then runs
every planter x offset (``--run-id``) x setting as a ``dem-run penetrate`` subprocess, timing its CPU (getrusage of
the child) and wall seconds. ``off`` is the full run; ``perturbed`` is the full run with a time step 0.05 % shorter:
its difference from ``off`` is the floor that any change of the trajectory reaches (DEM is chaotic). A finished run
(its ``.h5`` and ``.time.json``) is not run again, so the study can be stopped and continued. For each setting
against ``off`` on the same bed and offset it reports: the peak resistance and its relative difference; the RMS
difference of the resistance over the downward stroke (samples at the same times) as a fraction of the off run's
peak; every adhered-soil measure (contact, layer, cluster) as a mass difference in mean clumps and the difference in
the number of clumps in contact; the time-mean awake fraction; CPU, wall and compute time (``dem-run metrics``:
without the first chunk's start-up) and their ratios off / setting. Writes the per-run and per-pair figures to
``--json`` and the chart to ``--chart``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: the threshold settings compared (``off`` is the full run); ``default`` is the scene defaults
SETTINGS = {
    "off": ["solver.sleep=false"],
    # the floor: the full run with a time step 0.05 % shorter, a perturbation of the trajectory and nothing else
    "perturbed": ["solver.sleep=false", "solver.dt_fraction=0.1999"],
    "default": ["solver.sleep=true"],  # the scene's default thresholds (docs/dem_run.md, [solver])
    "medium": ["solver.sleep=true", "solver.sleep_speed_m_s=0.01", "solver.sleep_time_s=0.005",
               "solver.wake_force_fraction=0.6", "solver.wake_speed_m_s=0.04"],
    "loose": ["solver.sleep=true", "solver.sleep_speed_m_s=0.02", "solver.wake_force_fraction=0.8",
              "solver.wake_speed_m_s=0.08", "solver.wake_distance_mm=0.0"],
}
PLANTERS = {
    "conventional": ["--conventional"],
    "optimum": ["--params", "0.969,0.9378,0.3883,0.3048,0.3532,0.1861"],
}


def _py(args, env, log):
    """Run a stage's console command (``args[0]`` its cli module, e.g. ``dem_run.cli``) as a child; returns (wall s,
    CPU s of the child)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    mod, rest = args[0], args[1:]
    code = f"import sys; from {mod} import main; sys.argv[0] = {mod.split('.')[0]!r}; main()"
    with open(log, "w") as fh:
        res = subprocess.run([sys.executable, "-c", code, *rest], cwd=ROOT, env=env, stdout=fh,
                             stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise SystemExit(f"dem_sleep_study: {' '.join(args[:2])} failed (exit {res.returncode}); see {log}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def run_one(work: Path, bed: Path, stl: Path, planter: str, offset: str, setting: str, threads: int, env) -> dict:
    out = work / "runs" / f"{planter}-{offset}-{setting}{'' if threads == 1 else f'-t{threads}'}.h5"
    timing = out.with_suffix(".time.json")
    if not (out.is_file() and timing.is_file()):
        sets = sum([["--set", s] for s in SETTINGS[setting]], [])
        wall, cpu = _py(["dem_run.cli", "-q", "penetrate", str(bed), str(stl), "-o", str(out), "--run-id", offset,
                         "--threads", str(threads), *sets], env, out.with_suffix(".log"))
        timing.write_text(json.dumps({"wall_s": wall, "cpu_s": cpu, "threads": threads,
                                      "load": os.getloadavg()[0]}))
        print(f"{out.name}: {wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
    return dict(path=out, **json.loads(timing.read_text()))


def figures(path: Path) -> dict:
    from dem_run import metrics as mx

    m, fd, data = mx.compute(path)
    arrays, _ = data.group("adhesion")
    return dict(peak_N=m.peak_resistance_N, depth_at_peak_mm=m.depth_at_peak_mm, adhered_g=m.adhered_mass_g,
                n_contact=int(len(arrays.get("contact", []))), awake_fraction_mean=m.extra["awake_fraction_mean"],
                compute_s=m.extra["compute_time_s"], time=fd.time_s, resistance=fd.resistance_N, down=fd.descending,
                lost=m.extra["particles_lost"])


def compare(off: dict, on: dict, clump_g: float) -> dict:
    n = min(len(off["time"]), len(on["time"]))
    assert np.allclose(off["time"][:n], on["time"][:n], rtol=1e-3)  # the same samples (a step 0.05 % shorter)
    d = off["down"][:n]
    diff = on["resistance"][:n] - off["resistance"][:n]
    return dict(peak_rel=(on["peak_N"] - off["peak_N"]) / off["peak_N"],
                rms_down_frac=float(np.sqrt(np.mean(diff[d] ** 2)) / off["peak_N"]),
                rms_stroke_frac=float(np.sqrt(np.mean(diff ** 2)) / off["peak_N"]),
                adhered_clumps={k: (on["adhered_g"][k] - off["adhered_g"][k]) / clump_g for k in off["adhered_g"]},
                contact_count_diff=on["n_contact"] - off["n_contact"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--bed-set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="scene overrides of the bed (e.g. a wider bin); the study's folder is named after them")
    ap.add_argument("--name", default=None, help="the study's folder under --work (default: the preset)")
    ap.add_argument("--planters", nargs="+", default=list(PLANTERS), choices=list(PLANTERS))
    ap.add_argument("--offsets", nargs="+", default=["r1", "r2"])
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--work", type=Path, default=ROOT / "build" / "dem_sleep_study")
    ap.add_argument("--json", type=Path, default=None,
                    help="default: benchmarks/out/dem_sleep_study_NAME.json (NAME_tN at N > 1 threads)")
    ap.add_argument("--chart", type=Path, default=None, help="default: benchmarks/out/dem_sleep_study_NAME.png")
    a = ap.parse_args(argv)
    stem = (a.name or a.preset) + ("" if a.threads == 1 else f"_t{a.threads}")
    if a.json is None:
        a.json = ROOT / "benchmarks" / "out" / f"dem_sleep_study_{stem}.json"
    if a.chart is None:
        a.chart = ROOT / "benchmarks" / "out" / f"dem_sleep_study_{stem}.png"
    if "off" not in a.settings:
        a.settings = ["off", *a.settings]
    work = a.work / (a.name or a.preset)
    (work / "runs").mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, NUMBA_NUM_THREADS=str(max(a.threads, 1)))
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
    env["PYTHONPATH"] = str(ROOT)
    bed = work / "bed.h5"
    if not bed.is_file():
        sets = sum([["--set", s] for s in a.bed_set], [])
        wall, cpu = _py(["dem_run.cli", "-q", "bed", a.preset, "-o", str(bed), "--threads", str(a.threads), *sets],
                        env, work / "bed.log")
        print(f"bed: {wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
    stls = {}
    for name in a.planters:
        stls[name] = a.work / f"{name}.stl"
        if not stls[name].is_file():
            _py(["planter_mesh.cli", *PLANTERS[name], "-o", str(stls[name])], env, a.work / f"{name}.log")
    import h5py

    with h5py.File(bed, "r") as f:
        clump_g = float(np.mean(f["particles/soil/mass"][()])) * 1e3
    runs, pairs = [], []
    for planter in a.planters:
        for offset in a.offsets:
            res = {}
            for setting in a.settings:
                t = run_one(work, bed, stls[planter], planter, offset, setting, a.threads, env)
                fig = figures(t["path"])
                res[setting] = dict(fig, **t)
                runs.append(dict(planter=planter, offset=offset, setting=setting, wall_s=t["wall_s"],
                                 cpu_s=t["cpu_s"], load=t["load"], peak_N=fig["peak_N"],
                                 depth_at_peak_mm=fig["depth_at_peak_mm"], adhered_g=fig["adhered_g"],
                                 n_contact=fig["n_contact"], awake_fraction_mean=fig["awake_fraction_mean"],
                                 compute_s=fig["compute_s"], particles_lost=fig["lost"]))
            for setting in a.settings:
                if setting == "off":
                    continue
                c = compare(res["off"], res[setting], clump_g)
                c.update(planter=planter, offset=offset, setting=setting,
                         cpu_ratio=res["off"]["cpu_s"] / res[setting]["cpu_s"],
                         wall_ratio=res["off"]["wall_s"] / res[setting]["wall_s"],
                         compute_ratio=res["off"]["compute_s"] / res[setting]["compute_s"],
                         awake_fraction_mean=res[setting]["awake_fraction_mean"])
                pairs.append(c)
                print(f"{planter} {offset} {setting}: CPU x{c['cpu_ratio']:.2f}, compute x{c['compute_ratio']:.2f}, "
                      f"peak {100 * c['peak_rel']:+.1f} %, "
                      f"RMS {100 * c['rms_down_frac']:.1f} % of peak, adhered (clumps) "
                      + ", ".join(f"{k} {v:+.2f}" for k, v in c["adhered_clumps"].items())
                      + f", awake {c['awake_fraction_mean']:.3f}", flush=True)
    summary = {}
    for setting in a.settings:
        if setting == "off":
            continue
        ps = [p for p in pairs if p["setting"] == setting]
        summary[setting] = dict(
            overrides=SETTINGS[setting], pairs=len(ps),
            cpu_ratio_median=float(np.median([p["cpu_ratio"] for p in ps])),
            compute_ratio_median=float(np.median([p["compute_ratio"] for p in ps])),
            wall_ratio_median=float(np.median([p["wall_ratio"] for p in ps])),
            peak_rel_median_abs=float(np.median([abs(p["peak_rel"]) for p in ps])),
            rms_down_frac_median=float(np.median([p["rms_down_frac"] for p in ps])),
            peak_rel_max_abs=float(np.max([abs(p["peak_rel"]) for p in ps])),
            rms_down_frac_max=float(np.max([p["rms_down_frac"] for p in ps])),
            adhered_clumps_max_abs={k: float(np.max([abs(p["adhered_clumps"][k]) for p in ps]))
                                    for k in ps[0]["adhered_clumps"]},
            awake_fraction_mean=float(np.mean([p["awake_fraction_mean"] for p in ps])))
    command = " ".join(["benchmarks/dem_sleep_study.py", *(argv if argv is not None else sys.argv[1:])])
    doc = dict(preset=a.preset, bed_overrides=a.bed_set, threads=a.threads, mean_clump_g=clump_g, command=command,
               summary=summary, pairs=pairs, runs=runs)
    a.json.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    chart(pairs, a)
    print(json.dumps(summary, indent=1))
    return 0


def chart(pairs, a) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    marks = {"conventional": "o", "optimum": "s"}
    colours = {"perturbed": "0.5", "default": "C2", "medium": "C0", "loose": "C3"}
    for p in pairs:
        kw = dict(marker=marks.get(p["planter"], "^"), color=colours.get(p["setting"], "k"), ls="none")
        axes[0].plot(p["cpu_ratio"], 100 * abs(p["peak_rel"]), **kw)
        axes[1].plot(p["cpu_ratio"], 100 * p["rms_down_frac"], **kw)
    for ax, lab, target in ((axes[0], "|peak difference| [% of the full run's peak]", 3.0),
                            (axes[1], "RMS force difference, downward stroke [% of peak]", 5.0)):
        ax.axhline(target, color="0.6", lw=0.8, ls="--")
        ax.set_xlabel("CPU time of the penetration, full run / this run (same bed and offset)", fontsize=8)
        ax.set_ylabel(lab, fontsize=8)
    handles = [plt.Line2D([], [], color=c, marker="o", ls="none", label=s) for s, c in colours.items()
               if any(p["setting"] == s for p in pairs)]
    handles += [plt.Line2D([], [], color="k", marker=m, ls="none", label=n) for n, m in marks.items()
                if any(p["planter"] == n for p in pairs)]
    axes[1].legend(handles=handles, fontsize=7)
    fig.suptitle(f"sleeping bodies: speed against error, {a.name or a.preset}, {a.threads} thread(s), paired "
                 "(grey: full run, dt 0.05 % shorter: the floor)",
                 fontsize=9)
    fig.tight_layout()
    a.chart.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.chart, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
