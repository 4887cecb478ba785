"""The dem-run command line: presets, rayleigh, and the one-line errors of bad input (no engine needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dem_run import h5md
from dem_run import scene as sc
from dem_run.cli import cli
from tests.helpers import invoke


def dem(*args):
    return invoke(cli, "dem-run", list(args))


def test_presets_lists_all():
    code, out, err = dem("presets")
    assert code == 0, err
    names = [line.split()[0] for line in out.splitlines()]
    assert names == list(sc.PRESETS)
    assert "100000 clumps" in out


def test_presets_show_is_a_loadable_scene(tmp_path):
    code, out, err = dem("presets", "--show", "default")
    assert code == 0, err
    p = tmp_path / "mine.toml"
    p.write_text(out)
    assert sc.load(p).to_dict() == sc.load("default").to_dict() | {}
    code, _, err = dem("presets", "--show", "huge")
    assert code == 1 and err == ("dem-run: error: preset 'huge' is unknown; choose one of paper, default, test "
                                 "('dem-run presets')\n")


def test_rayleigh_prints_step_radius_fraction_dt():
    code, out, err = dem("rayleigh", "paper")
    assert code == 0, err
    assert "T_R = 0.000216496 s" in out
    assert "R = 1.5 mm" in out
    assert "dt_fraction = 0.2" in out
    assert "dt = 4.32992e-05 s" in out
    code, out, _ = dem("rayleigh", "paper", "--set", "solver.dt_fraction=0.1", "--json")
    summary = json.loads(out.splitlines()[-1])
    assert summary["metrics"]["dt_s"] == pytest.approx(0.1 * 2.164959e-4, rel=1e-6)


@pytest.mark.parametrize("text,needle", [
    ("[particles\n", "malformed TOML"),
    ("[particles]\ncolour = 1\n", "unknown key particles.colour"),
    ("[particles]\nsize_min_mm = -1.0\n", "particles.size_min_mm = -1.0: out of range"),
    ("[solver]\ndt_fraction = 3.0\n", "solver.dt_fraction = 3.0: above the stability limit"),
    ('[materials.soil]\ndensity = 2760.0\nshear_modulus = 1.5e6\npoisson = 0.7\n', "materials.soil.poisson"),
])
def test_bad_scene_one_line_exit_1_no_output(tmp_path, text, needle):
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    out = tmp_path / "run.h5"
    code, _, err = dem("run", str(scene), "-o", str(out))
    assert code == 1
    assert err.count("\n") == 1 and err.startswith(f"dem-run: error: {scene}: ")
    assert needle in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_restitution_out_of_range_cli(tmp_path):
    text = sc.preset_text("test").replace("restitution = 0.411", "restitution = 1.5")
    scene = tmp_path / "s.toml"
    scene.write_text(text)
    code, _, err = dem("rayleigh", str(scene))
    assert code == 1 and "interactions[soil,soil].restitution = 1.5" in err


def test_missing_scene_file(tmp_path):
    code, _, err = dem("bed", str(tmp_path / "nope.toml"), "-o", str(tmp_path / "b.h5"))
    assert code == 1 and "no such scene file" in err and err.count("\n") == 1


def test_run_usage_errors(tmp_path):
    code, _, err = dem("run", "test")
    assert code == 2 and "give SCENE and -o" in err
    code, _, err = dem("run", "test", "-o", "-")
    assert code == 2


def test_resume_without_interrupted_run(tmp_path):
    code, _, err = dem("run", "--resume", str(tmp_path / "r.h5"))
    assert code == 1 and "no interrupted run found" in err


def _stl(path, mesh):
    mesh.export(path)
    return path


def test_missing_stl(tmp_path):
    code, _, err = dem("penetrate", str(tmp_path / "bed.h5"), str(tmp_path / "p.stl"), "-o", str(tmp_path / "r.h5"))
    assert code == 1 and "p.stl: no such STL file" in err and not (tmp_path / "r.h5").exists()


def test_non_watertight_stl(tmp_path):
    import trimesh

    box = trimesh.creation.box((100.0, 100.0, 250.0))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    stl = _stl(tmp_path / "open.stl", open_box)
    code, _, err = dem("penetrate", str(tmp_path / "bed.h5"), str(stl), "-o", str(tmp_path / "r.h5"))
    assert code == 1 and "not watertight" in err and err.count("\n") == 1


def test_planter_in_metres_is_refused(tmp_path):
    import trimesh

    stl = _stl(tmp_path / "m.stl", trimesh.creation.cone(0.055, 0.25))
    code, _, err = dem("penetrate", str(tmp_path / "bed.h5"), str(stl), "-o", str(tmp_path / "r.h5"))
    assert code == 1 and "looks like metres" in err


def test_penetrate_refuses_a_run_file_as_bed(tmp_path):
    import trimesh

    stl = _stl(tmp_path / "c.stl", trimesh.creation.cone(55.0, 250.0))
    fake = tmp_path / "notabed.h5"
    h5md.RunFile.create(fake, schema=h5md.RUN_SCHEMA, scene_dict=sc.load("test").to_dict(), parameters={},
                        provenance={}, static=dict(species=np.zeros(1, int), radius=np.ones(1), mass=np.ones(1),
                                                   material=np.zeros(1, int), sphere_radius=np.ones(1),
                                                   sphere_body=np.zeros(1, int)),
                        box_lo=(0, 0, 0), box_hi=(1, 1, 1), observables=[]).close()
    code, _, err = dem("penetrate", str(fake), str(stl), "-o", str(tmp_path / "r.h5"))
    assert code == 1 and "schema 'dem_run.run/1' is not 'dem_run.bed/1'" in err
    code, _, err = dem("metrics", str(fake), "-o", str(tmp_path / "m.json"))
    assert code == 1 and "not a penetration run" in err and not (tmp_path / "m.json").exists()
    text = tmp_path / "x.h5"
    text.write_text("not hdf5")
    code, _, err = dem("metrics", str(text), "-o", str(tmp_path / "m.json"))
    assert code == 1 and "not an HDF5 file" in err


def test_run_with_a_moving_mesh_and_extra_wall(tmp_path):
    import trimesh

    trimesh.creation.cone(20.0, 60.0, sections=16).export(tmp_path / "cone.stl")
    text = sc.preset_text("test") + (
        '\n[[walls]]\npoint_mm = [0.0, 0.0, 0.0]\nnormal = [0.0, 0.0, 1.0]\nmaterial = "steel"\n'
        '\n[[meshes]]\nfile = "cone.stl"\nposition_mm = [0.0, 0.0, 150.0]\n'
        'motion_times_s = [0.0, 0.01]\nmotion_velocity_m_s = [[0.0, 0.0, -0.5], [0.0, 0.0, -0.5]]\n')
    text = text.replace("count = 500", "count = 30").replace("duration_s = 0.05", "duration_s = 0.01")
    scene = tmp_path / "s.toml"
    scene.write_text(text)
    out = tmp_path / "r.h5"
    code, _, err = dem("-q", "run", str(scene), "-o", str(out))
    assert code == 0, err
    data = h5md.open_run(out)
    _, t, off = data.observables["mesh_0_offset"]
    assert off[-1, 2] == pytest.approx(-0.5 * t[-1], rel=1e-9)
    assert "wall_0_force" in data.observables and "floor_force" in data.observables
    assert data.parameters["planes"][-1] == "wall_0"


def test_explicit_particle_list(tmp_path):
    (tmp_path / "bodies.csv").write_text("x_mm,y_mm,z_mm,template,radius_mm\n0,0,20,single,5\n30,0,20,double,4\n"
                                         "-30,0,20,2,3\n")
    text = sc.preset_text("test").replace("duration_s = 0.05", "duration_s = 0.005") + ""
    text = text.replace('insert_packing = 0.25', 'insert_packing = 0.25\nfile = "bodies.csv"')
    scene = tmp_path / "s.toml"
    scene.write_text(text)
    out = tmp_path / "r.h5"
    code, _, err = dem("-q", "run", str(scene), "-o", str(out))
    assert code == 0, err
    data = h5md.open_run(out)
    assert list(h5md.open_run(out).frame(0)["species"]) == [0, 1, 2]
    assert data.parameters["rayleigh_radius_m"] == pytest.approx(3e-3)
    (tmp_path / "bodies.csv").write_text("x_mm,y_mm,z_mm,template,radius_mm\n0,0,20,single,-5\n")
    code, _, err = dem("run", str(scene), "-o", str(out))
    assert code == 1 and "line 2: radius_mm = -5: radii must be > 0" in err


def test_run_with_a_hinged_mesh(tmp_path):
    """[[meshes]] hinge keys: the mesh turns about its hinge at the given angular speed (the recorded angle is the
    integral of the profile), its torque is about the hinge, and a bad hinge is refused in one line."""
    import math

    import trimesh

    trimesh.creation.box((40.0, 40.0, 4.0)).export(tmp_path / "plate.stl")
    mesh = ('\n[[meshes]]\nfile = "plate.stl"\nposition_mm = [0.0, 0.0, 150.0]\n'
            'motion_times_s = [0.0, 0.004, 0.004]\nmotion_velocity_m_s = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], '
            '[0.0, 0.0, 0.0]]\nhinge_point_mm = [20.0, 0.0, 150.0]\nhinge_axis = [0.0, 2.0, 0.0]\n'
            'angular_velocity_rad_s = [0.0, 0.0, 3.0]\n')
    base = sc.preset_text("test").replace("count = 500", "count = 30").replace("duration_s = 0.05",
                                                                              "duration_s = 0.01")
    scene = tmp_path / "s.toml"
    scene.write_text(base + mesh)
    out = tmp_path / "r.h5"
    code, _, err = dem("-q", "run", str(scene), "-o", str(out))
    assert code == 0, err
    data = h5md.open_run(out)
    _, t, ang = data.observables["mesh_0_angle"]
    expect = 3.0 * np.clip(np.asarray(t) - 0.004, 0.0, None)
    np.testing.assert_allclose(np.asarray(ang).reshape(-1), expect, atol=1e-12)
    assert "mesh_0_torque" in data.observables and math.isfinite(float(ang[-1]))
    for bad, message in (("hinge_axis = [0.0, 2.0, 0.0]", "hinge_axis = [0.0, 0.0, 0.0]"),
                         ("angular_velocity_rad_s = [0.0, 0.0, 3.0]", "angular_velocity_rad_s = [1.0, 2.0]")):
        scene.write_text(base + mesh.replace(bad, message))
        code, _, err = dem("-q", "run", str(scene), "-o", str(tmp_path / "bad.h5"))
        assert code == 1 and len(err.strip().splitlines()) == 1, err
        assert ("zero length" in err) if "axis" in bad else ("one value per motion_times_s knot" in err)
        assert not (tmp_path / "bad.h5").exists()
