"""H5MD layout, reader schema checks, checkpoint truncation and the XDMF sidecar (no engine needed)."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from beakplanter.errors import InputError, SchemaError
from dem_run import h5md
from dem_run import scene as sc


def _static(nb=4):
    return dict(species=np.array([0, 1, 2, 0]), radius=np.full(nb, 2e-3), mass=np.full(nb, 1e-4),
                material=np.zeros(nb, int), sphere_radius=np.full(7, 2e-3),
                sphere_body=np.array([0, 1, 1, 2, 2, 2, 3]))


def _bodies(nb, t):
    return dict(pos=np.full((nb, 3), t), vel=np.ones((nb, 3)) * t, quat=np.tile([1.0, 0, 0, 0], (nb, 1)),
                omega=np.zeros((nb, 3)))


def _make(path, schema=h5md.RUN_SCHEMA):
    s = sc.load("test")
    rf = h5md.RunFile.create(path, schema=schema, scene_dict=s.to_dict(), parameters={"seed": 3, "dt_s": 1e-4},
                             provenance={"tool": "dem-run"}, static=_static(), box_lo=(-1, -1, 0),
                             box_hi=(1, 1, 2), observables=[h5md.Observable("planter_force", (3,), "N"),
                                                            h5md.Observable("kinetic_energy", (), "J")])
    return rf


def test_layout_is_h5md_1_1(tmp_path):
    p = tmp_path / "r.h5"
    rf = _make(p)
    for k in range(3):
        rf.write_frame(10 * k, 1e-3 * k, _bodies(4, k), {"pos": np.zeros((7, 3)) + k})
        rf.sample("planter_force", 10 * k, 1e-3 * k, [0, 0, k])
        rf.sample("kinetic_energy", 10 * k, 1e-3 * k, 0.5 * k)
    rf.close()
    with h5py.File(p, "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == "dem-run"
        assert f["h5md/author"].attrs["name"]
        pos = f["particles/soil/position"]
        assert pos["value"].shape == (3, 4, 3) and pos["value"].attrs["unit"] == "m"
        assert list(pos["step"][()]) == [0, 10, 20] and pos["time"].attrs["unit"] == "s"
        assert pos["value"].compression == "gzip" and pos["value"].compression_opts == 4
        assert pos["value"].chunks is not None
        assert f["particles/soil/orientation/value"].shape == (3, 4, 4)
        assert f["particles/soil/box"].attrs["dimension"] == 3
        assert f["particles/spheres/position/value"].shape == (3, 7, 3)
        assert list(f["particles/spheres/species"][()]) == [0, 1, 1, 2, 2, 2, 0]
        assert f["observables/planter_force/value"].shape == (3, 3)
        assert f["parameters"].attrs["particles.count"] == 500
        assert f["parameters"].attrs["seed"] == 3
        assert json.loads(f["parameters"].attrs["scene_json"])["scene"]["name"] == "test"
    data = h5md.open_run(p)
    assert data.schema == h5md.RUN_SCHEMA
    assert data.scene["particles"]["count"] == 500
    np.testing.assert_array_equal(data.observables["planter_force"][2][:, 2], [0, 1, 2])
    fr = data.frame(-1)
    assert fr["time"] == pytest.approx(2e-3) and fr["pos"][0, 0] == 2.0 and fr["sphere_pos"].shape == (7, 3)


def test_checkpoint_truncates_later_frames_and_samples(tmp_path):
    p = tmp_path / "r.h5"
    rf = _make(p)
    rf.write_frame(0, 0.0, _bodies(4, 0), {"pos": np.zeros((7, 3))})
    rf.sample("kinetic_energy", 5, 5e-4, 1.0)
    state = {"x": np.arange(12.0).reshape(4, 3), "clock": np.array([5e-4, 5.0])}
    rf.write_checkpoint(5, 5e-4, state, {"protocol": {"phase": "settle"}, "wall_s": 1.5})
    rf.write_checkpoint(5, 5e-4, state, {"protocol": {"phase": "settle"}, "wall_s": 1.5})  # replaced, not added
    assert rf.ckpt_path.is_file() and "checkpoint" not in rf.h5
    rf.write_frame(10, 1e-3, _bodies(4, 1), {"pos": np.ones((7, 3))})
    rf.sample("kinetic_energy", 10, 1e-3, 2.0)
    rf.flush()
    rf.h5.close()  # as if killed: no further writes
    rf = h5md.RunFile(p, "r+")
    step, t, st, driver = rf.read_checkpoint()
    assert step == 5 and t == 5e-4 and driver["protocol"]["phase"] == "settle" and driver["wall_s"] == 1.5
    np.testing.assert_array_equal(st["x"], state["x"])
    assert rf.h5["particles/soil/position/value"].shape[0] == 1
    assert rf.h5["particles/spheres/position/value"].shape[0] == 1
    assert rf.h5["observables/kinetic_energy/value"].shape[0] == 1
    rf.close()
    rf.drop_checkpoint()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["r.h5"]


@pytest.mark.parametrize("schema,expect,err", [
    ("dem_run.bed/1", h5md.RUN_SCHEMA, "is not 'dem_run.run/1'"),
    ("dem_run.run/2", h5md.RUN_SCHEMA, "not supported"),
])
def test_reader_refuses_other_schemas(tmp_path, schema, expect, err):
    p = tmp_path / "x.h5"
    _make(p, schema=schema).close()
    with pytest.raises((InputError, SchemaError), match=err):
        h5md.open_run(p, expect)


def test_reader_refuses_foreign_hdf5_and_non_hdf5(tmp_path):
    p = tmp_path / "foreign.h5"
    with h5py.File(p, "w") as f:
        f["data"] = np.zeros(3)
    with pytest.raises(InputError, match="not a dem-run H5MD file"):
        h5md.open_run(p)
    q = tmp_path / "text.h5"
    q.write_text("hello")
    with pytest.raises(InputError, match="not an HDF5 file"):
        h5md.open_run(q)
    with pytest.raises(InputError, match="no such file"):
        h5md.open_run(tmp_path / "missing.h5")


def test_named_groups_round_trip(tmp_path):
    p = tmp_path / "b.h5"
    rf = _make(p, h5md.BED_SCHEMA)
    rf.write_group("bed", {"state/x": np.ones((2, 3)), "body/mass": np.array([1.0, 2.0])},
                   {"summary_json": json.dumps({"surface_z_m": 0.1})})
    rf.close()
    arrays, attrs = h5md.open_run(p, h5md.BED_SCHEMA).group("bed")
    assert set(arrays) == {"state/x", "body/mass"}
    assert attrs["summary_json"] == {"surface_z_m": 0.1}
    with pytest.raises(InputError, match="no /adhesion group"):
        h5md.open_run(p).group("adhesion")
