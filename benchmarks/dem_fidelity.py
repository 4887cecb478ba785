"""Fidelity study of the soil-bin experiment: how much model the penetration scene needs.

Runs configurations one choice at a time around a base scene and, on the conventional planter and the biomimetic
design (a2, b2, c2 = 0.3048, 0.3532, 0.1861, the design-box corner nearest the paper's optimum
0.30/0.35/0.19, with a1, b1, c1 = 0.969, 0.9378, 0.3883 at the PB centre of Table 2), records peak resistance,
the three adhered-mass definitions, depth at peak, bed bulk density and coordination number, the mass-conservation
and zero-force-before-contact checks, and the cost of every run (wall seconds AND CPU seconds of this process:
the machine is shared, CPU time is the comparable figure).

Every configuration is a set of scene overrides on the ``default`` preset (``--base``):

* ``bed`` overrides build their own bed (particle size, bin, half model, bed seed);
* ``pen`` overrides apply only to the penetration, on the *same* bed (dt fraction, integrator, friction limit,
  contact model): the bed's scene is patched while ``dem_run.penetrate`` reads it, so the comparison is not
  blurred by a different bed realisation;
* ``coarse_grain`` changes the particle radius scale s (γ·s, docs/physics.md §2) and scales the clump
  count by (s_default/s)³ so that the bed keeps the same solid volume per bin area;
* ``max_edge`` is the planter mesh resolution (``planter-mesh --max-edge``); ``offset_seed`` a replicate by a
  sideways planter offset on the same bed; ``bed_seed`` a replicate by a new bed.

The study base is ``default`` with the particles and the bin set by ``BASE`` below. Errors are measured against
the finest configuration that ran (smallest s, ``--reference`` to choose another). Results go to
``benchmarks/out/dem_fidelity.json`` and ``.csv`` (``--out``); beds and runs to a work folder (``--work``,
default ``build/dem_fidelity``); runs already there are reused, so the study can be extended or resumed.

    python benchmarks/dem_fidelity.py --quick                  # base + a replicate + dt 0.4, conventional only
    python benchmarks/dem_fidelity.py --only base,cg_1.5       # chosen configurations
    python benchmarks/dem_fidelity.py                          # everything (an hour or more on 2 cores)
    python benchmarks/dem_fidelity_chart.py                    # the error-against-cost chart from the JSON

Configurations run one after the other in this process, single-threaded (``--threads``), after a short warm-up
that loads the numba cache, so the figures are the engine's, not the start-up's.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import logging
import math
import os
import platform
import statistics
import subprocess
import sys
import time
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT_JSON = ROOT / "benchmarks" / "out" / "dem_fidelity.json"
SCHEMA = "benchmarks.dem_fidelity/1"

PB_CENTRE = dict(a1=0.969, b1=0.9378, c1=0.3883)
BIOMIMETIC = dict(a2=0.3048, b2=0.3532, c2=0.1861)
PLANTERS = ("conventional", "biomimetic")

#: the default preset's particles fill its 280 x 280 mm bin to ~185 mm with this many clumps at this s
DEFAULT_COUNT, DEFAULT_S, DEFAULT_BIN_MM = 2500, 3.0, 280.0

#: the study's base: s = 2 in a 160 x 160 mm bin (the buried part of either planter is < 40 mm across at 80 mm
#: depth, so 160 mm leaves > 4 tool widths; the bin series below checks it)
BASE = dict(coarse_grain=2.0, bin_mm=160.0)


@dataclass(frozen=True)
class Config:
    name: str
    group: str
    note: str = ""
    coarse_grain: float | None = None  # None: BASE's
    bin_mm: float | None = None  # None: BASE's
    depth_factor: float = 1.0  # clump count (bed height) relative to the base
    half_model: bool = False
    bed: tuple = ()  # extra bed overrides "section.key=value"
    pen: tuple = ()  # penetration-only overrides
    max_edge: float = 10.0
    offset_seed: int | None = None
    bed_seed: int = 0

    @property
    def s(self) -> float:
        return BASE["coarse_grain"] if self.coarse_grain is None else self.coarse_grain

    @property
    def bin(self) -> float:
        return BASE["bin_mm"] if self.bin_mm is None else self.bin_mm


CONFIGS = [
    Config("base", "base", "s = 2, 160 mm bin, dt 0.2 T_R, euler, edem friction, 10 mm mesh"),
    Config("rep_offset_1", "replicate", "planter offset seed 1 (same bed)", offset_seed=1),
    Config("rep_offset_2", "replicate", "planter offset seed 2 (same bed)", offset_seed=2),
    Config("rep_bed_1", "replicate", "new bed, seed 1", bed_seed=1),
    Config("cg_3", "size", "s = 3", coarse_grain=3.0),
    Config("cg_4", "size", "s = 4", coarse_grain=4.0),
    Config("cg_1.5", "size", "s = 1.5", coarse_grain=1.5),
    Config("dt_0.1", "dt", "dt 0.1 T_R", pen=("solver.dt_fraction=0.1",)),
    Config("dt_0.4", "dt", "dt 0.4 T_R", pen=("solver.dt_fraction=0.4",)),
    Config("verlet", "integrator", "velocity Verlet", pen=("solver.integrator='verlet'",)),
    Config("friction_thornton", "model", "Coulomb limit mu|F_n + 6 pi gamma R*|",
           pen=("solver.friction_limit='thornton'",)),
    Config("friction_hertz", "model", "Coulomb limit mu max(F_n, 0)", pen=("solver.friction_limit='hertz'",)),
    Config("hertz_mindlin", "model", "no cohesion (gamma = 0)", pen=("solver.contact='hertz-mindlin'",)),
    Config("rolling_relative", "model", "LIGGGHTS's cdt rolling rule (mu_r F_N R* against omega_i - omega_j)",
           pen=("solver.rolling='relative'",)),
    Config("half_model", "bin", "x >= 0 half with a frictionless symmetry wall", half_model=True),
    Config("bin_220", "bin", "220 mm bin", bin_mm=220.0),
    Config("bin_120", "bin", "120 mm bin", bin_mm=120.0),
    Config("shallow", "bin", "bed 70 % as deep (less soil below the tip)", depth_factor=0.7),
    Config("mesh_5", "mesh", "planter mesh max edge 5 mm", max_edge=5.0),
    Config("mesh_20", "mesh", "planter mesh max edge 20 mm", max_edge=20.0),
    Config("dt_0.05", "dt", "dt 0.05 T_R", pen=("solver.dt_fraction=0.05",)),
    Config("dt_0.6", "dt", "dt 0.6 T_R", pen=("solver.dt_fraction=0.6",)),
    Config("cg_1.25", "size", "s = 1.25", coarse_grain=1.25),
    Config("cg_3_bin280", "size", "the current default preset (s = 3, 280 mm bin, 2500 clumps)",
           coarse_grain=3.0, bin_mm=280.0),
]
BY_NAME = {c.name: c for c in CONFIGS}
QUICK = ("base", "rep_offset_1", "dt_0.4")


def clump_count(cfg: Config, base_count: int = DEFAULT_COUNT) -> int:
    """Clumps that give the base bed height in cfg's bin at cfg's s (solid volume ∝ count·s³)."""
    n = base_count * (DEFAULT_S / cfg.s) ** 3 * (cfg.bin / DEFAULT_BIN_MM) ** 2 * cfg.depth_factor
    if cfg.half_model:
        n /= 2
    return max(1, int(round(n)))


def bed_overrides(cfg: Config, base_count: int = DEFAULT_COUNT) -> list[str]:
    sets = [f"particles.coarse_grain={cfg.s}", f"particles.count={clump_count(cfg, base_count)}",
            f"bin.length_mm={cfg.bin}", f"bin.width_mm={cfg.bin}"]
    if cfg.half_model:
        sets.append("bin.half_model=true")
    return sets + list(cfg.bed)


def apply_overrides(scene, overrides):
    """A scene with ``section.key=value`` overrides (TOML values) applied, re-validated."""
    from dem_run import scene as sc

    if not overrides:
        return scene
    d = scene.to_dict()
    for ov in overrides:
        key, _, raw = ov.partition("=")
        section, name = key.strip().split(".")
        d.setdefault(section, {})[name] = tomllib.loads(f"v = {raw.strip()}")["v"]
    return sc.from_dict(d, scene.source)


@contextlib.contextmanager
def penetration_overrides(overrides):
    """While active, ``dem_run.formats.read_bed`` returns the bed's scene with ``overrides`` applied.

    ``dem_run.penetrate`` takes dt, integrator, contact law and friction limit from the bed's scene; this lets a
    configuration change them for the stroke alone, on the same bed (a workaround until penetrate takes
    overrides itself).
    """
    import dataclasses

    from dem_run import formats

    orig = formats.read_bed

    def patched(path):
        bed = orig(path)
        return dataclasses.replace(bed, scene=apply_overrides(bed.scene, overrides))

    formats.read_bed = patched
    try:
        yield
    finally:
        formats.read_bed = orig


def planter_stl(work: Path, which: str, max_edge: float) -> Path:
    stl = work / f"planter_{which}_e{max_edge:g}.stl"
    if stl.exists():
        return stl
    exe = str(Path(sys.executable).with_name("planter-mesh"))
    if which == "conventional":
        args = ["--conventional"]
    else:
        p = {**PB_CENTRE, **BIOMIMETIC}
        args = ["--params", ",".join(f"{p[k]:.6g}" for k in ("a1", "b1", "c1", "a2", "b2", "c2"))]
    subprocess.run([exe, "-q", *args, "--max-edge", f"{max_edge:g}", "-o", str(stl)], check=True)
    return stl


@dataclass
class Timer:
    wall_s: float = 0.0
    cpu_s: float = 0.0

    @contextlib.contextmanager
    def measure(self):
        w, c = time.perf_counter(), time.process_time()
        try:
            yield self
        finally:
            self.wall_s += time.perf_counter() - w
            self.cpu_s += time.process_time() - c


@dataclass
class Row:
    config: str
    group: str
    planter: str
    note: str
    coarse_grain: float
    bin_mm: float
    n_particles: int
    dt_s: float
    peak_resistance_N: float
    peak_smoothed_N: float
    depth_at_peak_mm: float
    adhered_contact_g: float
    adhered_layer_g: float
    adhered_cluster_g: float
    pen_wall_s: float
    pen_cpu_s: float
    pen_loop_wall_s: float
    bed_wall_s: float
    bed_cpu_s: float
    bed_bulk_density_kg_m3: float
    bed_coordination: float
    bed_surface_mm: float
    particles_lost: int
    force_before_contact_N: float
    steps: int
    bed_file: str
    mean_resistance_deep_N: float  # mean over the last DEEP_BAND_M of the descent: far less noisy than the peak
    extra: dict = field(default_factory=dict)


def make_bed(cfg: Config, work: Path, base: str, threads: int, base_count: int, timer: Timer) -> Path:
    from beakplanter import provenance
    from dem_run import bed as bd
    from dem_run import scene as sc

    sets = bed_overrides(cfg, base_count)
    key = bd.bed_key(sc.load(base, sets), cfg.bed_seed)[:12]
    path = work / f"bed_{key}.h5"
    if not path.exists():
        with timer.measure():
            bd.make_bed(base, str(path), seed=cfg.bed_seed, threads=threads, overrides=sets,
                        provenance=provenance.make(tool="dem_fidelity", seed=cfg.bed_seed))
        (work / f"bed_{key}.cost.json").write_text(json.dumps(asdict(timer)))
    else:
        cost = work / f"bed_{key}.cost.json"
        if cost.exists():
            c = json.loads(cost.read_text())
            timer.wall_s, timer.cpu_s = c["wall_s"], c["cpu_s"]
    return path


def recorded_bed(run: Path) -> str:
    """The bed file a penetration run was made from (its parameters record it)."""
    from dem_run import h5md

    return h5md.open_run(run, h5md.RUN_SCHEMA).parameters["bed_file"]


#: the band of the downward stroke (ending at full depth) over which the mean resistance is taken
DEEP_BAND_M = 0.010


def run_config(cfg: Config, work: Path, base: str, planters, threads: int, base_count: int, log) -> list[Row]:
    import numpy as np

    from beakplanter import provenance
    from dem_run import metrics as mx
    from dem_run import penetrate as pn

    bt = Timer()
    done = [work / f"run_{cfg.name}_{w}.h5" for w in planters]
    if all(r.exists() and r.with_suffix(".cost.json").exists() for r in done):
        # finished runs keep the bed they ran on, even if the preset has changed since (a new bed key)
        bed = Path(recorded_bed(done[0]))
        cost = bed.with_name(bed.stem + ".cost.json")
        if cost.exists():
            c = json.loads(cost.read_text())
            bt.wall_s, bt.cpu_s = c["wall_s"], c["cpu_s"]
    else:
        bed = make_bed(cfg, work, base, threads, base_count, bt)
    log(f"{cfg.name}: bed {bed.name} ({bt.wall_s:.0f} s wall, {bt.cpu_s:.0f} s CPU)")
    rows = []
    for which in planters:
        stl = planter_stl(work, which, cfg.max_edge)
        run = work / f"run_{cfg.name}_{which}.h5"
        cost_file = run.with_suffix(".cost.json")
        pt = Timer()
        loop = float("nan")
        if not (run.exists() and cost_file.exists()):
            seed = 0 if cfg.offset_seed is None else cfg.offset_seed
            with penetration_overrides(cfg.pen), pt.measure():
                res = pn.penetrate(str(bed), str(stl), str(run), seed=seed, offset_seed=cfg.offset_seed is not None,
                                   run_id=f"{cfg.name}_{which}", threads=threads,
                                   provenance=provenance.make(tool="dem_fidelity", seed=seed))
            loop = res.wall_time_s
            cost_file.write_text(json.dumps(dict(wall_s=pt.wall_s, cpu_s=pt.cpu_s, loop_wall_s=loop)))
        c = json.loads(cost_file.read_text())
        m, fd, _ = mx.compute(str(run))
        e = m.extra
        deep = fd.descending & (fd.depth_m >= fd.depth_m.max() - DEEP_BAND_M)
        rows.append(Row(cfg.name, cfg.group, which, cfg.note, cfg.s, cfg.bin, e["n_particles"], e["dt_s"],
                        m.peak_resistance_N, e["peak_resistance_smoothed_N"], m.depth_at_peak_mm,
                        m.adhered_mass_g["contact"], m.adhered_mass_g["layer"], m.adhered_mass_g["cluster"],
                        c["wall_s"], c["cpu_s"], c["loop_wall_s"], bt.wall_s, bt.cpu_s,
                        e["bed_bulk_density_kg_m3"], e["bed_coordination_number"], e["bed_surface_mm"],
                        e["particles_lost"], e["force_before_contact_N"], e["steps"], bed.name,
                        float(np.mean(fd.resistance_N[deep])) if np.any(deep) else float("nan"),
                        extra=dict(energy_J=e["energy_J"], max_depth_mm=e["max_depth_mm"],
                                   planter_offset_mm=e["planter_offset_mm"],
                                   adhered_particles_contact=e["adhered_particles_contact"])))
        r = rows[-1]
        log(f"{cfg.name}/{which}: peak {r.peak_resistance_N:.2f} N at {r.depth_at_peak_mm:.1f} mm, adhered "
            f"{r.adhered_contact_g:.2f}/{r.adhered_layer_g:.2f}/{r.adhered_cluster_g:.2f} g, "
            f"{r.pen_wall_s:.0f} s wall, {r.pen_cpu_s:.0f} s CPU")
    return rows


# --- analysis (pure functions over the rows, tested) -----------------------------------------------------

#: adhered-mass errors are relative to max(reference, this): the finest runs hold ~0 g, and a relative error of a
#: near-zero mass means nothing; 10 g is below the paper's 15-25 g, so one 4 g clump counts as a 40 % error
ADHERED_FLOOR_G = 10.0


def rel_err(value: float, ref: float, floor: float = 1e-9) -> float:
    return abs(value - ref) / max(abs(ref), floor)


def pick_reference(rows: list[dict], planters=PLANTERS) -> str | None:
    """The finest configuration: smallest s among those with every planter, ties broken by the base bin."""
    have = {}
    for r in rows:
        have.setdefault(r["config"], set()).add(r["planter"])
    full = [r for r in rows if have[r["config"]] >= set(planters) and r["group"] in ("base", "size")]
    if not full:
        return None
    best = min(full, key=lambda r: (r["coarse_grain"], abs(r["bin_mm"] - BASE["bin_mm"])))
    return best["config"]


def replicate_noise(rows: list[dict]) -> dict:
    """Per planter and response: relative sample std over the base and its replicates (None if < 2 runs)."""
    out = {}
    for p in {r["planter"] for r in rows}:
        reps = [r for r in rows if r["planter"] == p and r["group"] in ("base", "replicate")]
        d = {}
        for key in ("peak_resistance_N", "adhered_contact_g", "mean_resistance_deep_N"):
            v = [r[key] for r in reps if key in r]
            if len(v) < 2:
                d[key] = None
                continue
            floor = ADHERED_FLOOR_G if key == "adhered_contact_g" else 1e-9
            d[key] = statistics.stdev(v) / max(abs(statistics.fmean(v)), floor)
        d["n"] = len(reps)
        out[p] = d
    return out


def add_errors(rows: list[dict], reference: str) -> None:
    ref = {r["planter"]: r for r in rows if r["config"] == reference}
    for r in rows:
        f = ref.get(r["planter"])
        if f is None:
            r["peak_error"] = r["adhered_error"] = float("nan")
            continue
        r["peak_error"] = rel_err(r["peak_resistance_N"], f["peak_resistance_N"])
        r["adhered_error"] = rel_err(r["adhered_contact_g"], f["adhered_contact_g"], ADHERED_FLOOR_G)
        if "mean_resistance_deep_N" in r and "mean_resistance_deep_N" in f:
            r["deep_error"] = rel_err(r["mean_resistance_deep_N"], f["mean_resistance_deep_N"])


def summarize(rows: list[dict], reference: str, noise: dict, planters=PLANTERS) -> list[dict]:
    """One point per configuration: cost (mean per penetration), worst error over planters and responses,
    whether conventional > biomimetic in both responses as in the reference, within tolerance or not."""
    tol = {}
    for key in ("peak_resistance_N", "adhered_contact_g"):
        vals = [noise.get(p, {}).get(key) for p in planters]
        vals = [v for v in vals if v is not None]
        tol[key] = max([0.10] + vals)
    out = []
    configs = list(dict.fromkeys(r["config"] for r in rows))

    def order(rs):
        by = {r["planter"]: r for r in rs}
        if not set(planters) <= set(by):
            return None
        a, b = by[planters[0]], by[planters[1]]
        return (a["peak_resistance_N"] > b["peak_resistance_N"], a["adhered_contact_g"] > b["adhered_contact_g"])

    ref_order = order([r for r in rows if r["config"] == reference])
    for c in configs:
        rs = [r for r in rows if r["config"] == c]
        pe = max(r["peak_error"] for r in rs)
        ae = max(r["adhered_error"] for r in rs)
        o = order(rs)
        de = [r["deep_error"] for r in rs if "deep_error" in r]
        out.append(dict(deep_error=max(de) if de else float("nan"),
                        config=c, group=rs[0]["group"], note=rs[0]["note"], planters=len(rs),
                        cpu_s=statistics.fmean(r["pen_cpu_s"] for r in rs),
                        wall_s=statistics.fmean(r["pen_wall_s"] for r in rs),
                        bed_cpu_s=rs[0]["bed_cpu_s"], n_particles=rs[0]["n_particles"],
                        peak_error=pe, adhered_error=ae, error=max(pe, ae),
                        same_order=None if o is None or ref_order is None else o == ref_order,
                        within=bool(pe <= tol["peak_resistance_N"] and ae <= tol["adhered_contact_g"])))
    return out


def pareto(points: list[dict], cost="cpu_s", err="error") -> list[str]:
    """Configurations no other configuration beats on both cost and error (lower is better), cheapest first.

    Replicates are the noise floor of the base configuration, not configurations of their own: left out."""
    pts = [p for p in points if math.isfinite(p[err]) and math.isfinite(p[cost]) and p["group"] != "replicate"]
    front, best = [], math.inf
    for p in sorted(pts, key=lambda p: (p[cost], p[err])):
        if p[err] < best:
            front.append(p["config"])
            best = p[err]
    return front


def analyse(rows: list[dict], reference: str | None = None) -> dict:
    reference = reference or pick_reference(rows)
    noise = replicate_noise(rows)
    if reference is not None:
        add_errors(rows, reference)
    points = summarize(rows, reference, noise) if reference is not None else []
    return dict(reference=reference, noise=noise, points=points, pareto=pareto(points))


def table_md(rows: list[dict]) -> str:
    head = ("| config | planter | particles | peak [N] | depth [mm] | adhered contact / layer / cluster [g] | "
            "deep mean [N] | pen. CPU [s] | pen. wall [s] | bed CPU [s] | peak err | deep err |")
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(f"| {r['config']} | {r['planter']} | {r['n_particles']} | {r['peak_resistance_N']:.2f} | "
                     f"{r['depth_at_peak_mm']:.1f} | {r['adhered_contact_g']:.1f} / {r['adhered_layer_g']:.1f} / "
                     f"{r['adhered_cluster_g']:.1f} | {r.get('mean_resistance_deep_N', math.nan):.2f} | "
                     f"{r['pen_cpu_s']:.0f} | {r['pen_wall_s']:.0f} | {r['bed_cpu_s']:.0f} | "
                     f"{100 * r.get('peak_error', math.nan):.1f} % | {100 * r.get('deep_error', math.nan):.1f} % |")
    return "\n".join(lines) + "\n"


def write_results(rows: list[dict], out_json: Path, meta: dict, reference: str | None = None) -> dict:
    from beakplanter.atomic import atomic_open

    res = analyse(rows, reference)
    doc = dict(schema=SCHEMA, **meta, **res, rows=rows)
    out_json.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(out_json, "w") as fh:
        json.dump(doc, fh, indent=1)
    cols = [k for k in rows[0] if k != "extra"] if rows else []
    with atomic_open(out_json.with_suffix(".csv"), "w") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return doc


def warm_up(work: Path, threads: int) -> None:
    """Load every kernel from the numba cache on a tiny bed and stroke, so the first configuration's cost is fair."""
    from beakplanter import provenance
    from dem_run import bed as bd
    from dem_run import penetrate as pn

    bed = work / "warm_bed.h5"
    sets = ["particles.count=30", "bed.settle_max_s=0.02", "bed.compact_max_s=0.02", "bed.relax_s=0.0",
            "penetration.depth_mm=5.0", "penetration.dwell_s=0.0", "penetration.hold_s=0.0"]
    bd.make_bed("test", str(bed), seed=0, threads=threads, overrides=sets, provenance=provenance.make())
    pn.penetrate(str(bed), str(planter_stl(work, "conventional", 20.0)), str(work / "warm_run.h5"), seed=0,
                 threads=threads, provenance=provenance.make())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=OUT_JSON, help="results JSON (a CSV goes beside it)")
    ap.add_argument("--work", type=Path, default=ROOT / "build" / "dem_fidelity", help="beds and runs")
    ap.add_argument("--base", default="default", help="preset or scene file the overrides apply to")
    ap.add_argument("--base-count", type=int, default=DEFAULT_COUNT,
                    help="clumps of the base scene at s = 3 in a 280 mm bin (scaled per configuration)")
    ap.add_argument("--only", default=None, help="comma-separated configuration names (default: all)")
    ap.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK)} on the conventional planter")
    ap.add_argument("--planters", default=",".join(PLANTERS))
    ap.add_argument("--reference", default=None, help="configuration the errors are measured against")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--list", action="store_true", help="print the configurations and exit")
    a = ap.parse_args(argv)
    if a.list:
        for c in CONFIGS:
            print(f"{c.name:18s} {c.group:10s} {clump_count(c, a.base_count):6d} clumps  {c.note}")
        return 0
    os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    names = list(QUICK) if a.quick else (a.only.split(",") if a.only else [c.name for c in CONFIGS])
    unknown = [n for n in names if n not in BY_NAME]
    if unknown:
        ap.error(f"unknown configuration(s) {', '.join(unknown)}; see --list")
    planters = ["conventional"] if a.quick else a.planters.split(",")
    a.work.mkdir(parents=True, exist_ok=True)

    def log(msg):
        line = f"{time.strftime('%H:%M:%S')} {msg}"
        print(line, flush=True)
        with open(a.work / "log.txt", "a") as fh:
            fh.write(line + "\n")

    old = {}
    if a.out.exists():
        with contextlib.suppress(ValueError, KeyError):
            old = {(r["config"], r["planter"]): r for r in json.loads(a.out.read_text())["rows"]}
    warm_up(a.work, a.threads)
    for n in names:
        try:
            for r in run_config(BY_NAME[n], a.work, a.base, planters, a.threads, a.base_count, log):
                old[(r.config, r.planter)] = asdict(r)
            old.pop((n, "-"), None)
        except Exception as exc:  # one failing configuration (e.g. an unstable dt) must not lose the others
            log(f"{n}: FAILED {type(exc).__name__}: {exc}")
            old[(n, "-")] = dict(config=n, failed=f"{type(exc).__name__}: {exc}")
        rows = [r for r in old.values() if "failed" not in r]
        order = {c.name: i for i, c in enumerate(CONFIGS)}
        rows.sort(key=lambda r: (order.get(r["config"], 99), r["planter"]))
        meta = dict(machine=f"{platform.node()} ({os.cpu_count()} CPUs, shared)", threads=a.threads,
                    base=a.base, study_base=BASE, base_count=a.base_count,
                    failed=[r for r in old.values() if "failed" in r],
                    updated=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        doc = write_results(rows, a.out, meta, a.reference)
    print(table_md(doc["rows"]))
    print(f"reference: {doc['reference']}; Pareto front: {', '.join(doc['pareto'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
