"""Y1 against an independent code: the cone penetration of ``benchmarks/dem_peer_penetrate.py`` run by LIGGGHTS and
by dem-run in LIGGGHTS's model, on the same bed.

LIGGGHTS settles the 20,000-sphere ``pen20k`` bed once; both codes push the 100 mm cone from its surface to 70 mm
at 0.1 m/s with Hertz-Mindlin, tangential history, no cohesion and LIGGGHTS's constant-directional-torque rolling
friction (dem-run ``rolling = "relative"``). The resistance must agree within 10 % at the peak and in every 10 mm
bin of depth (bins below 5 % of the peak: within 10 % of that 5 %). Slow (minutes of CPU per code); skipped
where LIGGGHTS is not installed (``apt-get install -y liggghts``) or the cone mesh is missing. Set
``DEM_PEER_WORK`` to a folder to keep the settled bed between runs.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _peer():
    spec = importlib.util.spec_from_file_location("dem_peer_penetrate", ROOT / "benchmarks" / "dem_peer_penetrate.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["dem_peer_penetrate"] = mod
    spec.loader.exec_module(mod)
    return mod


def bins_10mm(depth_m, force, max_mm=70.0):
    """Mean force in each 10 mm bin of depth from the surface down to ``max_mm``."""
    d = np.asarray(depth_m) * 1e3
    out = {}
    for lo in np.arange(0.0, max_mm, 10.0):
        sel = (d >= lo) & (d < lo + 10.0)
        out[f"{lo:.0f}-{lo + 10:.0f}_mm"] = float(np.mean(np.asarray(force)[sel])) if np.any(sel) else float("nan")
    return out


def test_bins_cover_the_stroke():
    depth = np.linspace(-0.005, 0.07, 751)
    b = bins_10mm(depth, np.where(depth > 0, depth * 300, 0.0))
    assert list(b) == [f"{k}-{k + 10}_mm" for k in range(0, 70, 10)]
    assert b["30-40_mm"] == pytest.approx(0.035 * 300, rel=1e-2)


@pytest.mark.slow
def test_cone_penetration_agrees_with_liggghts(tmp_path_factory):
    from dem_run import bench

    if not bench.liggghts_available():
        pytest.skip("LIGGGHTS is not installed (apt-get install -y liggghts): no cross-check against it")
    peer = _peer()
    if not peer.CONE.exists():
        pytest.skip(f"the peers' cone mesh {peer.CONE.name} is missing (set DEM_PEER_CONE to its path)")
    work = Path(os.environ.get("DEM_PEER_WORK") or tmp_path_factory.mktemp("peer"))
    work.mkdir(parents=True, exist_ok=True)
    restart, dump, zs, _ = peer.settled_bed(work)
    lig = peer.run_liggghts(work, restart, zs, "plain", bench.DT, rolling=True)
    dem = peer.run_dem(work, dump, zs, "plain", bench.DT, rolling=True, rolling_model="relative")
    curves = {name: np.loadtxt(work / f"curve_{name}_plain.txt", ndmin=2) for name in ("liggghts", "demrun")}
    assert dem["peak_N"] == pytest.approx(lig["peak_N"], rel=0.10), (dem["peak_N"], lig["peak_N"])
    b_lig = bins_10mm(curves["liggghts"][:, 0], curves["liggghts"][:, 1])
    b_dem = bins_10mm(curves["demrun"][:, 0], curves["demrun"][:, 1])
    # 10 % of the bin's force; in the shallow bins below 5 % of the peak (a few grain contacts, 0.1-1 N) 10 % of
    # what a bin at 5 % of the peak carries, so that grain-scale noise there is not read as a model difference
    floor = 0.05 * lig["peak_N"]
    bad = {k: (b_dem[k], b_lig[k]) for k in b_lig
           if not abs(b_dem[k] - b_lig[k]) <= 0.10 * max(abs(b_lig[k]), floor)}
    assert not bad, f"bins off by more than 10 % (dem-run, LIGGGHTS): {bad}"
