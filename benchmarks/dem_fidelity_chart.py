"""Error against cost of the fidelity study (``benchmarks/dem_fidelity.py``): one point per configuration.

x: CPU seconds of one penetration (mean over the planters; CPU time because the 2-core machine is shared);
y: the worst error against the finest configuration, over both planters and both responses (peak resistance,
adhered mass), in %. The Pareto front (no configuration both cheaper and more accurate) is drawn as a line, the
10 % band and the replicate noise as horizontal lines; open markers flag configurations that reverse the
conventional > biomimetic ordering of the reference.

    python benchmarks/dem_fidelity_chart.py [--json benchmarks/out/dem_fidelity.json]
        [-o benchmarks/out/dem_fidelity.png]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GROUP_COLOURS = {"base": "k", "replicate": "0.55", "size": "C0", "dt": "C1", "integrator": "C2", "model": "C3",
                 "bin": "C4", "mesh": "C5"}


def chart(doc: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [p for p in doc["points"] if math.isfinite(p["error"]) and p["cpu_s"] > 0]
    front = set(doc.get("pareto", []))
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    seen = set()
    for p in pts:
        g = p["group"]
        col = GROUP_COLOURS.get(g, "C7")
        err = max(100 * p["error"], 0.05)  # the reference itself sits at the bottom of the log axis
        filled = p.get("same_order") is not False
        ax.plot(p["cpu_s"], err, "o", ms=6 if p["config"] in front else 4.5, color=col,
                mfc=col if filled else "none", label=None if g in seen else g)
        seen.add(g)
        ax.annotate(p["config"], (p["cpu_s"], err), fontsize=6, xytext=(3, 2), textcoords="offset points")
    fr = sorted((p for p in pts if p["config"] in front), key=lambda p: p["cpu_s"])
    if fr:
        ax.step([p["cpu_s"] for p in fr], [max(100 * p["error"], 0.05) for p in fr], where="post", color="C3",
                lw=1.0, alpha=0.7, label="Pareto front")
    ax.axhline(10, color="0.4", ls="--", lw=0.7, label="10 %")
    noise = [v.get("peak_resistance_N") for v in doc.get("noise", {}).values()]
    noise = [v for v in noise if v]
    if noise:
        ax.axhline(100 * max(noise), color="0.6", ls=":", lw=0.8, label="replicate noise (peak)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("CPU seconds per penetration run (shared 2-core machine, 1 thread)")
    ax.set_ylabel("worst error vs reference [%]")
    ax.set_title(f"dem-run fidelity: error against cost (reference: {doc.get('reference')}; open = ordering "
                 f"reversed)", fontsize=9)
    ax.legend(fontsize=6, loc="lower left", ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "out" / "dem_fidelity.json")
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "benchmarks" / "out" / "dem_fidelity.png")
    a = ap.parse_args(argv)
    doc = json.loads(a.json.read_text())
    p = chart(doc, a.out)
    print(f"wrote {p} ({p.stat().st_size // 1024} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
