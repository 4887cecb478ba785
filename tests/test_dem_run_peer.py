"""Y1 against an independent code: the cone penetration of ``benchmarks/dem_peer_penetrate.py`` run by LIGGGHTS and
by dem-run in LIGGGHTS's model, on the same bed.

LIGGGHTS settles the 20,000-sphere ``pen20k`` bed once; both codes push the 100 mm cone from its surface to 70 mm
at 0.1 m/s with Hertz-Mindlin, tangential history, no cohesion and LIGGGHTS's constant-directional-torque rolling
friction (dem-run ``rolling = "relative"``). One run is one realisation of a chaotic stroke: LIGGGHTS's own peak
spans 15.2-19.6 N over time steps 0.1 % apart. Each code therefore runs the ensemble of four time steps of the
script (``ENSEMBLE_SCALES``), and the ensemble means must agree within 10 % at the peak and in every 10 mm bin of
depth (bins below 5 % of the peak: within 10 % of that 5 %). Slow: eight strokes of about 2.5 min of CPU each.
Skipped where LIGGGHTS is not installed (``apt-get install -y liggghts``) or the cone mesh is missing. Set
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


def test_bins_cover_the_stroke():
    depth = np.linspace(-0.005, 0.07, 751)
    b = _peer().bins_10mm(depth, np.where(depth > 0, depth * 300, 0.0))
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
    ens = peer.ensemble(work, restart, dump, zs)
    lig, dem = ens["codes"]["liggghts"]["stats"], ens["codes"]["dem-run"]["stats"]
    # 10 % of the figure; in the shallow bins below 5 % of the peak (a few grain contacts, 0.1-1 N) 10 % of
    # what a bin at 5 % of the peak carries, so that grain-scale noise there is not read as a model difference
    floor = 0.05 * lig["peak_N"]["mean"]
    bad = {k: (dem[k]["mean"], lig[k]["mean"]) for k in lig
           if not abs(dem[k]["mean"] - lig[k]["mean"]) <= 0.10 * max(abs(lig[k]["mean"]), floor)}
    assert not bad, f"ensemble means off by more than 10 % (dem-run, LIGGGHTS): {bad}"
