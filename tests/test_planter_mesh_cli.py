"""The planter-mesh command: every input kind, the outputs, the STL header, usage errors."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import trimesh

from beakplanter import __version__
from planter_mesh.cli import cli
from planter_mesh.formats import read_info, read_stl
from tests.helpers import invoke

S1 = (0.9851, 0.9078, 0.4116, 0.30348, 0.2880, 0.1851)
BBD01 = (0.969, 0.9378, 0.3883, 0.3048, 0.2378, 0.15915)  # tests/data/doe_table7.csv run bbd01


def run(*args):
    return invoke(cli, "planter-mesh", [str(a) for a in args])


def params_arg(p):
    return ",".join(repr(float(v)) for v in p)


def test_params_with_all_outputs(tmp_path):
    out, info, png, vdir = tmp_path / "s1.stl", tmp_path / "s1.json", tmp_path / "s1.png", tmp_path / "valves"
    code, stdout, stderr = run("--params", params_arg(S1), "-o", out, "--info", info, "--preview", png,
                               "--valves", vdir, "--json")
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary["status"] == "ok" and str(out) in summary["outputs"]
    rec = read_info(info)
    stl = read_stl(out)
    assert re.fullmatch(rf"planter-mesh {re.escape(__version__)} params-sha256:[0-9a-f]{{16}}", stl.header)
    assert stl.params_hash == rec.params_sha256[:16] and stl.version == __version__
    assert len(stl.triangles) == rec.triangles
    body = trimesh.load(out, force="mesh")
    assert body.is_watertight and body.is_winding_consistent
    assert body.volume == pytest.approx(rec.volume_mm3, rel=1e-5)
    assert rec.mass_kg == pytest.approx(rec.volume_mm3 * 7850e-9)
    assert rec.bbox_size_mm == pytest.approx([110, 100, 250], abs=0.5)
    assert rec.profile == {"a1": S1[0], "b1": S1[1], "c1": S1[2], "a2": S1[3], "b2": S1[4], "c2": S1[5]}
    assert 1.95 <= rec.wall_thickness_mm["min"] <= rec.wall_thickness_mm["max"] <= 2.05
    assert rec.plug["enters"] and rec.plug["top_z_mm"] <= 250
    vols = []
    for side in ("a", "b"):
        path = vdir / f"s1_valve_{side}.stl"
        assert read_stl(path).params_hash == stl.params_hash
        v = trimesh.load(path, force="mesh")
        assert v.is_watertight
        vols.append(v.volume)
        assert rec.valves[side]["volume_mm3"] == pytest.approx(v.volume, rel=1e-5)
    assert sum(vols) == pytest.approx(body.volume, rel=1e-5)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert rec.outputs["preview"] == str(png)
    assert rec.provenance["tool"] == "planter-mesh"


def test_output_is_deterministic_and_hash_tracks_inputs(tmp_path):
    a, b, c = tmp_path / "a.stl", tmp_path / "b.stl", tmp_path / "c.stl"
    assert run("--params", params_arg(S1), "-o", a)[0] == 0
    assert run("--params", params_arg(S1), "-o", b)[0] == 0
    assert a.read_bytes() == b.read_bytes()
    assert run("--params", params_arg(S1), "--wall", "2.5", "-o", c)[0] == 0
    assert read_stl(c).params_hash != read_stl(a).params_hash


def test_conventional(tmp_path):
    out, info = tmp_path / "c.stl", tmp_path / "c.json"
    code, _, stderr = run("--conventional", "-o", out, "--info", info)
    assert code == 0, stderr
    rec = read_info(info)
    assert rec.conventional and rec.profile == "conventional"
    assert trimesh.load(out, force="mesh").is_watertight


def test_fit_json_input_matches_params(tmp_path):
    from beakfit.formats import GaussFit, GaussTerm, write_fit

    fit = GaussFit(terms=[GaussTerm(*S1[:3]), GaussTerm(*S1[3:])], r2=0.99, rmse=0.02, rmse_n=0.02, sse=0.04,
                   n_points=100)
    path = tmp_path / "fit.json"
    write_fit(path, fit, provenance={"tool": "test"})
    assert run(path, "-o", tmp_path / "f.stl")[0] == 0
    assert run("--params", params_arg(S1), "-o", tmp_path / "p.stl")[0] == 0
    assert (tmp_path / "f.stl").read_bytes() == (tmp_path / "p.stl").read_bytes()


def test_optimum_json_input_matches_params(tmp_path):
    from optimize.formats import Optimum, write_optimum

    opt = Optimum(factors={"a2": 0.3048, "b2": 0.3532, "c2": 0.1861}, fixed={"a1": 0.969, "b1": 0.9378, "c1": 0.3883},
                  D=0.9, d={"Y1": 0.9, "Y2": 0.9}, predicted={"Y1": 16.0, "Y2": 12.3})
    path = tmp_path / "optimum.json"
    write_optimum(path, opt, provenance={"tool": "test"})
    code, _, stderr = run(path, "-o", tmp_path / "o.stl", "--info", tmp_path / "o.json")
    assert code == 0, stderr
    assert run("--params", "0.969,0.9378,0.3883,0.3048,0.3532,0.1861", "-o", tmp_path / "p.stl")[0] == 0
    assert (tmp_path / "o.stl").read_bytes() == (tmp_path / "p.stl").read_bytes()
    # a calibration, not a validation: the planter's length was chosen so that this design weighs the paper's
    # 0.676 kg; the independent check of the mass is the analytic conical shell
    # (test_planter_mesh_geometry.test_conventional_volume_matches_the_analytic_conical_shell)
    assert read_info(tmp_path / "o.json").mass_kg == pytest.approx(0.676, rel=0.01)


@pytest.mark.parametrize("form", ["--design", "positional"])
def test_design_row_matches_params(tmp_path, form):
    table = "tests/data/doe_table7.csv"
    args = ["--design", table] if form == "--design" else [table]
    code, _, stderr = run(*args, "--run", "bbd01", "-o", tmp_path / "d.stl")
    assert code == 0, stderr
    assert run("--params", params_arg(BBD01), "-o", tmp_path / "p.stl")[0] == 0
    assert (tmp_path / "d.stl").read_bytes() == (tmp_path / "p.stl").read_bytes()


def test_unknown_run_is_an_error_naming_it(tmp_path):
    code, _, stderr = run("--design", "tests/data/doe_table7.csv", "--run", "nosuch", "-o", tmp_path / "d.stl")
    assert code == 1 and "nosuch" in stderr and stderr.count("\n") == 1


def test_wrong_schema_is_an_error(tmp_path):
    path = tmp_path / "x.json"
    path.write_text(json.dumps({"schema": "doe.model/1"}))
    code, _, stderr = run(path, "-o", tmp_path / "x.stl")
    assert code == 1 and "doe.model/1" in stderr and stderr.count("\n") == 1
    assert not (tmp_path / "x.stl").exists()


@pytest.mark.parametrize("args", [
    [],
    ["--conventional", "--params", "1,0.9,0.4,0.3,0.3,0.2"],
    ["--design", "tests/data/doe_table7.csv"],
    ["--params", "1,0.9,0.4,0.3,0.3,0.2", "--run", "bbd01"],
    ["--params", "1,0.9,0.4,0.3,0.3"],
    ["--params", "1,0.9,0.4,x,0.3,0.2"],
    ["--conventional", "--max-edge", "-3"],
])
def test_usage_errors_exit_2(tmp_path, args):
    code, _, stderr = run(*args, "-o", tmp_path / "u.stl")
    assert code == 2 and stderr.count("\n") == 1 and "usage error" in stderr, stderr
    assert not (tmp_path / "u.stl").exists()


def test_stl_to_stdout_is_refused():
    code, _, stderr = run("--conventional", "-o", "-")
    assert code == 2


def test_max_edge_flag(tmp_path):
    info = tmp_path / "m.json"
    assert run("--conventional", "--max-edge", "8", "-o", tmp_path / "m.stl", "--info", info)[0] == 0
    rec = read_info(info)
    assert rec.resolution["max_edge_mm"] == 8 and rec.resolution["chord_tol_mm"] is None
    tri = read_stl(tmp_path / "m.stl").triangles
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
    assert edges.max() <= 8 + 1e-4  # float32 on disk


def test_preview_of_a_fine_mesh_is_drawn_from_a_coarser_copy(monkeypatch):
    import planter_mesh.preview as preview
    from planter_mesh.mesh import Resolution, make_planter
    from planter_mesh.profile import Geometry, Profile

    monkeypatch.setattr(preview, "_MAX_DRAWN", 100)
    png = preview.render(make_planter(Profile.cone(), Geometry(), Resolution.make()))
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) < 300_000


@pytest.mark.parametrize("table", ["tests/data/doe_table4.csv", "tests/data/doe_table7.csv"])
def test_every_paper_design_point_builds(table):
    from doe.formats import read_design
    from planter_mesh.inputs import profile_from_design
    from planter_mesh.mesh import Resolution, make_planter
    from planter_mesh.profile import Geometry

    for run_id in read_design(table).run_ids:
        p = make_planter(profile_from_design(table, run_id), Geometry(), Resolution.make())
        assert p.checks["body"]["watertight"] and p.shape.plug.enters, run_id
        assert 0.5 < p.mass_kg < 0.85, run_id


def test_three_term_profile(tmp_path):
    info = tmp_path / "t.json"
    code, _, stderr = run("--params", params_arg((*S1, 0.05, 0.6, 0.1)), "-o", tmp_path / "t.stl", "--info", info)
    assert code == 0, stderr
    assert read_info(info).profile["c3"] == 0.1
