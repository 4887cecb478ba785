"""Stability chart of the dem-run integrators: error of a resolved quantity against dt / T_R (0.05 ... 2).

Two quantities, each for ``euler`` (semi-implicit, default), ``verlet`` and ``explicit-euler``:
(a) the realised restitution of a soil-soil Hertz-Mindlin impact (r = 0.75 mm, e = 0.411, 0.5 m/s);
(b) a small cohesive soil bed (EDEM JKR, Table 3 soil, ~250 spheres falling onto a steel floor): its peak kinetic
    energy over the settling window, relative to the dt = 0.05 T_R run.
Every point is run twice: with the stability watch as configured (default limits) and with the watch disarmed
(huge limits) to see where the scheme truly blows up. Filled markers: run completed; 'x': the watch stopped it;
'+': with the watch disarmed the run produced NaN or an overlap beyond the particle radius.

    .venv/bin/python benchmarks/dem_stability.py [--quick] [-o benchmarks/out/dem_stability.png]

Prints one line per point and writes the PNG. Timings are irrelevant here; run on a shared machine it takes
~1-3 min (``--quick``: fewer dt values).
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from beakplanter.errors import SimulationError  # noqa: E402
from dem_run.engine import Engine, EngineConfig, PairTable, rayleigh_step  # noqa: E402

R = 0.75e-3
RHO, G, NU = 2760.0, 1.5e6, 0.35
TR = rayleigh_step(R, RHO, G, NU)


def soil(contact_gamma=True, e=0.411):
    g = [[4.982, 2.027], [2.027, 0.0]] if contact_gamma else [[0.0, 0.0], [0.0, 0.0]]
    return PairTable.from_materials(density=[RHO, 7800], G=[G, 70e9], nu=[NU, 0.3], pair_gamma=g,
                                    pair_e=[[e, 0.599], [0.599, 0.5]], pair_mu=[[0.78, 0.5], [0.5, 0.5]],
                                    pair_mu_r=[[0.148, 0.015], [0.015, 0.0]])


def restitution(frac, integrator, armed):
    dt = frac * TR
    watch = dict() if armed else dict(watch_overlap=1.0, energy_factor=1e30)
    cfg = EngineConfig(dt=dt, gravity=(0, 0, 0), contact="hertz-mindlin", integrator=integrator,
                       domain_lo=(-0.05, -0.05, -0.05), domain_hi=(0.05, 0.05, 0.05), check_interval=1, **watch)
    v0 = 0.5
    gap = v0 * dt * 1.5
    eng = Engine(cfg, soil(False), body_pos=[[-R - gap / 2, 0, 0], [R + gap / 2, 0, 0]],
                 body_vel=[[v0 / 2, 0, 0], [-v0 / 2, 0, 0]], body_scale=[R, R])
    t_h = 2.87 * ((eng.body_masses()[0] / 2) ** 2 / (R / 2 * soil(False).E_star[0, 0] ** 2 * v0)) ** 0.2
    try:
        eng.run(int(3 * t_h / dt) + 20)
    except SimulationError as exc:
        return None, str(exc)
    v = eng.bodies()["vel"]
    if not np.all(np.isfinite(v)):
        return None, "nan"
    return (v[1, 0] - v[0, 0]) / v0, ""


def bed(frac, integrator, armed, n=250, t_end=0.03, seed=0):
    dt = frac * TR
    watch = dict() if armed else dict(watch_overlap=1.0, energy_factor=1e30)
    rng = np.random.default_rng(seed)
    w = 12e-3
    x = []
    while len(x) < n:
        p = np.array([rng.uniform(R, w - R), rng.uniform(R, w - R), rng.uniform(R, 0.04)])
        if all(np.linalg.norm(p - q) > 2.05 * R for q in x):
            x.append(p)
    cfg = EngineConfig(dt=dt, integrator=integrator, domain_lo=(-0.01, -0.01, -0.01), domain_hi=(0.03, 0.03, 0.06),
                       **watch)
    planes = [((0, 0, 0), (0, 0, 1), 1), ((0, 0, 0), (1, 0, 0), 1), ((w, 0, 0), (-1, 0, 0), 1),
              ((0, 0, 0), (0, 1, 0), 1), ((0, w, 0), (0, -1, 0), 1)]
    eng = Engine(cfg, soil(True), body_pos=np.array(x), body_scale=np.full(n, R), planes=planes)
    steps = int(t_end / dt)
    chunk = max(1, steps // 60)
    ke = 0.0
    try:
        done = 0
        while done < steps:
            eng.run(min(chunk, steps - done))
            done += chunk
            k = eng.kinetic_energy()
            if not math.isfinite(k):
                return None, "nan"
            ke = max(ke, k)
    except SimulationError as exc:
        return None, str(exc)
    return ke, ""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("-o", "--out", default=os.path.join(os.path.dirname(__file__), "out", "dem_stability.png"))
    args = ap.parse_args(argv)
    fracs = [0.05, 0.2, 0.5, 1.0, 1.5, 2.0] if args.quick else [0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.2, 1.5, 2.0]
    integrators = ["euler", "verlet", "explicit-euler"]
    print(f"T_R = {TR:.4e} s (r = {R * 1e3} mm soil); quantity: restitution (input 0.411) and bed peak KE")
    res = {}
    for case, fn in (("restitution", restitution), ("bed", bed)):
        for integ in integrators:
            for armed in (True, False):
                rows = []
                for f in fracs:
                    val, msg = fn(f, integ, armed)
                    rows.append((f, val, msg))
                    short = msg.split("): ", 1)[-1].split("; reduce")[0][:70] if msg else ""
                    print(f"{case:11s} {integ:14s} watch={'on ' if armed else 'off'} dt/T_R={f:5.2f} "
                          f"value={'-' if val is None else f'{val:.6g}'} {short}")
                res[(case, integ, armed)] = rows
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = {"euler": "C0", "verlet": "C1", "explicit-euler": "C3"}
    for ax, case in zip(axes, ("restitution", "bed"), strict=True):
        for idx, integ in enumerate(integrators):
            ok = res[(case, integ, True)]
            raw = res[(case, integ, False)]
            if case == "restitution":
                ref = 0.411
            else:
                ref = next(v for f, v, _ in res[("bed", "euler", True)] if v is not None)
            xs = [f for f, v, _ in ok if v is not None]
            ys = [abs(v / ref - 1) + 1e-7 for f, v, _ in ok if v is not None]
            ax.plot(xs, ys, "o-", color=colors[integ], label=integ)
            xs2 = [f for f, v, _ in raw if v is not None]
            ys2 = [abs(v / ref - 1) + 1e-7 for f, v, _ in raw if v is not None]
            ax.plot(xs2, ys2, ":", color=colors[integ], alpha=0.6)
            for f, v, _ in ok:
                if v is None:
                    ax.plot([f], [3.0 * 2.2**idx], "x", color=colors[integ], ms=9, mew=2)
            for f, v, _ in raw:
                if v is None:
                    ax.plot([f], [4.5 * 2.2**idx], "+", color=colors[integ], ms=10, mew=2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("dt / T_R")
        ax.axvline(0.2, color="0.6", lw=0.8)
        ax.set_title("soil-soil impact: |e_out/e_in - 1|" if case == "restitution"
                     else "cohesive bed, 250 spheres: |peak KE / KE(euler, 0.05 T_R) - 1|")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(title="solid: watch on; dotted: off\nx: watch stopped  +: blew up", fontsize=8)
    fig.suptitle(f"dem-run integrator stability (T_R = {TR:.3g} s, default dt = 0.2 T_R)")
    fig.tight_layout()
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
