"""Random designs around the paper's design space: every one is either refused with a message that names
what to change, or built closed, with the wall, bounding box and valves right."""

from __future__ import annotations

import re

import numpy as np
import pytest
import trimesh

from planter_mesh.mesh import Resolution, make_planter
from planter_mesh.profile import Geometry, GeometryError, Profile

LOW = np.array([0.9486, 0.8856, 0.3577, 0.3034, 0.2378, 0.1322])  # Table 2
HIGH = np.array([0.9894, 0.9900, 0.4189, 0.4918, 0.3532, 0.1861])


def _check_one(rng):
    mid, half = (LOW + HIGH) / 2, (HIGH - LOW) / 2
    params = mid + half * rng.uniform(-3, 3, 6)
    geom = Geometry(width_x_mm=float(rng.choice([90.0, 110.0])), width_y_mm=float(rng.choice([100.0, 120.0])),
                    bill_length_mm=float(rng.uniform(150, 250)), wall_mm=float(rng.choice([1.5, 2.0, 3.0])))
    res = Resolution.make(max_edge_mm=[None, 4.0, 10.0][int(rng.integers(3))])
    try:
        p = make_planter(Profile.from_flat(params), geom, res)
    except GeometryError as exc:
        assert re.search(r"; (try (raising|lowering) \S+|check|use a smaller)", str(exc)), str(exc)
        return "refused"
    body = trimesh.Trimesh(p.body.vertices, p.body.faces, process=False)
    assert body.is_watertight and body.is_winding_consistent and body.volume > 0
    assert sum(p.valve_volumes_mm3.values()) == pytest.approx(p.volume_mm3, rel=1e-9)
    w = p.wall_thickness_mm
    assert abs(w["min"] - geom.wall_mm) < 0.01 * geom.wall_mm and abs(w["max"] - geom.wall_mm) < 0.01 * geom.wall_mm
    size = p.bbox_max_mm - p.bbox_min_mm
    assert np.abs(size - [geom.width_x_mm, geom.width_y_mm, geom.height_mm]).max() <= 0.5
    assert p.shape.plug.enters
    return "built"


def test_random_designs_fast():
    rng = np.random.default_rng(7)
    outcomes = [_check_one(rng) for _ in range(10)]
    assert "built" in outcomes


@pytest.mark.slow
def test_random_designs_many():
    rng = np.random.default_rng(11)
    outcomes = [_check_one(rng) for _ in range(150)]
    assert outcomes.count("built") > 50
