"""planter-mesh formats: binary STL writer/reader and the info JSON reader."""

from __future__ import annotations

import json

import numpy as np
import pytest

from beakplanter.errors import InputError, SchemaError
from planter_mesh.cli import cli
from planter_mesh.formats import read_info, read_stl, stl_header, write_stl
from tests.helpers import invoke

TETRA_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_stl_round_trip_header_and_normals(tmp_path):
    path = tmp_path / "t.stl"
    write_stl(path, TETRA_V, TETRA_F, "ab" * 32)
    raw = path.read_bytes()
    assert len(raw) == 84 + 50 * 4 and raw[:80].rstrip() == stl_header("ab" * 32).rstrip()
    stl = read_stl(path)
    assert stl.params_hash == "ab" * 8 and stl.header.startswith("planter-mesh ")
    np.testing.assert_allclose(stl.triangles, TETRA_V[TETRA_F])
    centroid = stl.triangles.mean(1) - TETRA_V.mean(0)
    assert ((stl.normals * centroid).sum(1) > 0).all()  # outward
    np.testing.assert_allclose(np.linalg.norm(stl.normals, axis=1), 1, rtol=1e-6)


def test_truncated_and_ascii_stl_are_refused(tmp_path):
    path = tmp_path / "t.stl"
    write_stl(path, TETRA_V, TETRA_F, "0" * 64)
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(InputError, match="should be"):
        read_stl(path)
    path.write_bytes(b"solid x\n" + b" " * 200)
    with pytest.raises(InputError, match="ASCII"):
        read_stl(path)


def test_read_info_refuses_other_schemas_and_missing_fields(tmp_path):
    info = tmp_path / "i.json"
    assert invoke(cli, "planter-mesh", ["--conventional", "-o", str(tmp_path / "c.stl"), "--info", str(info)])[0] == 0
    doc = json.loads(info.read_text())
    assert read_info(info).triangles == doc["triangles"]
    doc["schema"] = "planter_mesh.info/2"
    info.write_text(json.dumps(doc))
    with pytest.raises(SchemaError, match="planter_mesh.info/2"):
        read_info(info)
    doc["schema"] = "planter_mesh.info/1.1"  # a minor version may only add fields
    doc["new_field"] = 1
    info.write_text(json.dumps(doc))
    assert read_info(info).mass_kg == doc["mass_kg"]
    del doc["mass_kg"]
    info.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="mass_kg"):
        read_info(info)
    info.write_text("not json")
    with pytest.raises(InputError, match="not JSON"):
        read_info(info)
