"""Is the workflow's optimum better than the conventional planter beyond the replicate noise?

The workflow (``make``) runs each comparison planter once (its SEED). This script re-runs them on the same bed
with N more replicate seeds (``dem-run penetrate --seed``: with the preset's ``replicate = "offset"`` each
seed shifts the planter sideways by up to one mean particle diameter, the noise floor of
``docs/dem_fidelity.md``), then reports mean ± sd of the peak resistance and adhered mass per planter and the
paired difference conventional − optimum (same seed, same offset) with a paired t-test, for a build folder of an
unreplicated ``make``. (``make REPLICATES=K`` replicates the whole workflow instead: K blocks of the designs and K
verification runs, paired by block.)

    python benchmarks/workflow_replicates.py build/default-s0 [--seeds 4] [--cases conventional,optimum,S1,S2,S3,S4]

Runs land in ``BUILD/replicates/CASE-sSEED/`` (existing metrics are reused); the summary goes to
``BUILD/replicates/summary.json`` and stdout. One run at a time, one thread each, retried once at half
the step if the stability watch stops it (as the workflow does, ``RETRY_UNSTABLE``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run_case(build: Path, case: str, seed: int, bindir: Path, base_seed: int = 0) -> dict:
    if seed == base_seed:
        path = build / "compare" / case / "metrics.json"
    else:
        out = build / "replicates" / f"{case}-s{seed}"
        path = out / "metrics.json"
        failed = out / "failed.txt"
        if failed.exists():
            return dict(peak_N=float("nan"), adhered_g=float("nan"), failed=failed.read_text().strip())
        if not path.exists():
            out.mkdir(parents=True, exist_ok=True)
            stl = build / "compare" / case / "planter.stl"
            run = subprocess.run([str(bindir / "dem-run"), "-q", "penetrate", str(build / "bed.h5"), str(stl),
                                  "--run-id", case, "--seed", str(seed), "--threads", "1", "--retry-unstable", "1",
                                  "-o", str(out / "run.h5")], stderr=subprocess.PIPE, text=True)
            if run.returncode != 0:  # e.g. the stability watch: recorded, not averaged in
                failed.write_text(run.stderr.strip().splitlines()[-1] if run.stderr.strip() else "failed")
                return run_case(build, case, seed, bindir, base_seed)
            subprocess.run([str(bindir / "dem-run"), "-q", "metrics", str(out / "run.h5"), "-o", str(path)],
                           check=True)
    m = json.loads(path.read_text())
    adh = m["adhered_mass_g"]
    return dict(peak_N=float(m["peak_resistance_N"]), adhered_g=float(adh["contact"] if isinstance(adh, dict)
                                                                        else adh))


def summary(vals: list[float]) -> dict:
    """Mean and sd over the runs that finished (NaN: a run the stability watch stopped)."""
    a = np.asarray(vals, float)
    ok = a[np.isfinite(a)]
    return dict(mean=float(ok.mean()) if len(ok) else float("nan"),
                sd=float(ok.std(ddof=1)) if len(ok) > 1 else float("nan"), n=len(ok), n_failed=int(len(a) - len(ok)),
                values=[float(v) for v in a])


def paired(a: list[float], b: list[float]) -> dict:
    from scipy import stats

    d = np.asarray(a) - np.asarray(b)
    keep = np.isfinite(d)
    d, a, b = d[keep], np.asarray(a)[keep], np.asarray(b)[keep]
    se = d.std(ddof=1) / math.sqrt(len(d)) if len(d) > 1 else float("nan")
    p = float(stats.ttest_rel(a, b).pvalue) if len(d) > 1 and np.any(d != d[0]) else float("nan")
    return dict(mean=float(d.mean()), se=float(se), p_value=p, values=[float(v) for v in d])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("build", type=Path, help="the workflow's build folder (holds bed.h5 and compare/)")
    ap.add_argument("--seeds", type=int, default=4, help="N replicate seeds after the workflow's own")
    ap.add_argument("--base-seed", type=int, default=0, help="the workflow's SEED (its runs are in compare/)")
    ap.add_argument("--cases", default="conventional,optimum,S1,S2,S3,S4")
    a = ap.parse_args(argv)
    bindir = Path(sys.executable).parent
    os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
    if not (a.build / "bed.h5").exists():
        print(f"workflow_replicates: {a.build}/bed.h5 is missing; run make first", file=sys.stderr)
        return 1
    cases = a.cases.split(",")
    seeds = list(range(a.base_seed, a.base_seed + a.seeds + 1))
    res = {c: [run_case(a.build, c, s, bindir, a.base_seed) for s in seeds] for c in cases}
    doc = {"seeds": seeds, "cases": {}}
    print(f"{'planter':14s} {'peak [N] mean ± sd':>22s} {'adhered [g] mean ± sd':>24s}  peaks")
    for c in cases:
        pk = summary([r["peak_N"] for r in res[c]])
        ad = summary([r["adhered_g"] for r in res[c]])
        doc["cases"][c] = dict(peak_N=pk, adhered_g=ad)
        fails = [f"seed {s}: {r['failed']}" for s, r in zip(seeds, res[c], strict=True) if "failed" in r]
        doc["cases"][c]["failed"] = fails
        print(f"{c:14s} {pk['mean']:10.2f} ± {pk['sd']:5.2f} {ad['mean']:14.2f} ± {ad['sd']:5.2f}   "
              + " ".join(f"{v:.1f}" for v in pk["values"]) + (f"   ({len(fails)} stopped)" if fails else ""))
    if "conventional" in res and "optimum" in res:
        d = paired([r["peak_N"] for r in res["conventional"]], [r["peak_N"] for r in res["optimum"]])
        doc["conventional_minus_optimum_peak_N"] = d
        print(f"conventional − optimum, paired by seed: {d['mean']:+.2f} ± {d['se']:.2f} N (se), "
              f"p = {d['p_value']:.3g}")
    tmp = a.build / "replicates" / "summary.json.tmp"
    tmp.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_text(json.dumps(doc, indent=1))
    tmp.replace(a.build / "replicates" / "summary.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
