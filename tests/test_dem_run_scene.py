"""Scene files: presets, defaults, validation messages that name the key."""

from __future__ import annotations

import pytest

from beakplanter.errors import InputError
from dem_run import scene as sc


@pytest.mark.parametrize("name", sc.PRESETS)
def test_presets_load_and_round_trip(name):
    s = sc.load(name)
    assert s.scene.name == name
    assert s.source == f"preset:{name}"
    assert [m.name for m in s.materials] == ["soil", "steel"]
    again = sc.from_dict(s.to_dict(), "again")
    assert again.to_dict() == s.to_dict()
    assert again.digest() == s.digest()


def test_paper_preset_is_table3_and_100k():
    s = sc.load("paper")
    assert s.particles.count == 100_000
    assert s.particles.mix == (0.60, 0.25, 0.15)
    assert s.particles.radius_range_m == pytest.approx((1.5e-3, 3.0e-3))
    soil = s.material("soil")
    assert (soil.density, soil.shear_modulus, soil.poisson) == (2760.0, 1.5e6, 0.35)
    ss = {i.key: i for i in s.interactions}
    assert ss[("soil", "soil")].surface_energy == 4.982 and ss[("soil", "steel")].restitution == 0.599
    assert s.rayleigh().dt_s == pytest.approx(0.2 * 2.164959e-4, rel=1e-6)


def test_preset_file_wins_over_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "test").write_text('[scene]\nname = "mine"\n')
    assert sc.load("test").scene.name == "mine"


def test_defaults_without_materials_are_table3():
    s = sc.loads("[particles]\ncount = 10\n")
    assert s.particles.count == 10
    assert {i.key for i in s.interactions} == {("soil", "soil"), ("soil", "steel")}


def test_coarse_grain_scales_radius_gamma_and_dt():
    base = sc.loads("")
    cg = sc.loads("[particles]\ncoarse_grain = 2.0\n")
    assert cg.particles.radius_range_m[0] == pytest.approx(2 * base.particles.radius_range_m[0])
    assert cg.rayleigh().dt_s == pytest.approx(2 * base.rayleigh().dt_s)
    g = {i.key: i.surface_energy for i in cg.effective_interactions()}
    assert g[("soil", "soil")] == pytest.approx(2 * 4.982)


def test_diameter_basis_halves_radius():
    s = sc.loads('[particles]\nsize_basis = "diameter"\n')
    assert s.particles.radius_range_m == pytest.approx((0.75e-3, 1.5e-3))


@pytest.mark.parametrize("text,needle", [
    ("[particles]\ncolour = 3\n", "unknown key particles.colour"),
    ("[nonsense]\n", "unknown section [nonsense]"),
    ("[particles]\nsize_min_mm = 0.0\n", "particles.size_min_mm = 0.0: out of range"),
    ("[particles]\nsize_min_mm = -1.0\n", "particles.size_min_mm"),
    ("[particles]\nsize_min_mm = 3.5\n", "particles.size_max_mm = 3.0 is below particles.size_min_mm"),
    ("[particles]\ncount = 1.5\n", "particles.count = 1.5: expected an integer"),
    ("[particles]\nmix = [0.5, 0.5, 0.5]\n", "particles.mix"),
    ('[solver]\nintegrator = "rk4"\n', "solver.integrator = 'rk4': choose one of euler, verlet, explicit-euler"),
    ("[solver]\ndt_fraction = 1.5\n", "solver.dt_fraction = 1.5: above the stability limit"),
    ('[solver]\nfriction_limit = "x"\n', "solver.friction_limit"),
    ("[bin]\nhalf_model = 1\n", "bin.half_model = 1: expected true or false"),
    ("[materials.soil]\ndensity = 2760.0\nshear_modulus = 1.5e6\npoisson = 0.5\n", "materials.soil.poisson"),
    ("[materials.soil]\ndensity = 2760.0\nshear_modulus = 1.5e6\n", "materials.soil.poisson is missing"),
    ("[materials.soil]\ndensity = 2760.0\nshear_modulus = 1.5e6\npoisson = 0.3\nhardness = 1\n",
     "unknown key materials.soil.hardness"),
])
def test_bad_values_name_the_key(text, needle):
    with pytest.raises(InputError) as exc:
        sc.loads(text, "s.toml")
    msg = str(exc.value)
    assert msg.startswith("s.toml: ")
    assert needle in msg
    assert "\n" not in msg


def _with_interactions(body: str) -> str:
    return ('[materials.soil]\ndensity = 2760.0\nshear_modulus = 1.5e6\npoisson = 0.35\n'
            '[materials.steel]\ndensity = 7850.0\nshear_modulus = 7e10\npoisson = 0.3\n' + body)


def test_restitution_out_of_range_names_pair():
    text = _with_interactions(
        '[[interactions]]\nmaterials = ["soil", "soil"]\nsurface_energy = 1.0\nrestitution = 1.2\n'
        'friction = 0.5\nrolling_friction = 0.1\n')
    with pytest.raises(InputError, match=r"interactions\[soil,soil\]\.restitution = 1.2"):
        sc.loads(text, "s.toml")


def test_missing_interaction_for_wall_material():
    text = _with_interactions(
        '[[interactions]]\nmaterials = ["soil", "soil"]\nsurface_energy = 1.0\nrestitution = 0.5\n'
        'friction = 0.5\nrolling_friction = 0.1\n')
    with pytest.raises(InputError, match=r"bin.wall_material: no \[\[interactions\]\] for materials"):
        sc.loads(text, "s.toml")


def test_malformed_toml_one_line():
    with pytest.raises(InputError, match=r"^s.toml: malformed TOML"):
        sc.loads("[particles\ncount = 3", "s.toml")


def test_missing_file_and_unknown_preset(tmp_path):
    with pytest.raises(InputError, match="no such scene file"):
        sc.load(tmp_path / "nope.toml")
    with pytest.raises(InputError, match="preset 'huge' is unknown"):
        sc.preset_text("huge")


def test_overrides():
    s = sc.load("test", ["solver.dt_fraction=0.1", "solver.integrator=verlet", "particles.count=7"])
    assert s.solver.dt_fraction == 0.1 and s.solver.integrator == "verlet" and s.particles.count == 7
    with pytest.raises(InputError, match="unknown key solver.dtfraction"):
        sc.load("test", ["solver.dtfraction=0.1"])
    with pytest.raises(InputError, match="SECTION.KEY=VALUE"):
        sc.load("test", ["dt_fraction"])


def test_meshes_and_walls_parse():
    s = sc.loads('[[walls]]\npoint_mm = [0, 0, 10]\nnormal = [0, 0, 1]\n'
                 '[[meshes]]\nfile = "p.stl"\nposition_mm = [0, 0, 100]\n'
                 'motion_times_s = [0.0, 0.5]\nmotion_velocity_m_s = [[0, 0, -0.2], [0, 0, 0]]\n')
    assert s.walls[0].point_mm == (0.0, 0.0, 10.0)
    assert s.meshes[0].motion_velocity_m_s == ((0.0, 0.0, -0.2), (0.0, 0.0, 0.0))
    with pytest.raises(InputError, match=r"meshes\[0\]: motion_times_s and motion_velocity_m_s"):
        sc.loads('[[meshes]]\nfile = "p.stl"\nmotion_times_s = [0.0, 0.5]\n')


def test_digest_changes_with_physics():
    a = sc.load("test")
    b = sc.load("test", ["bed.compact_pressure_kPa=12.0"])
    assert a.digest(("particles", "bed")) != b.digest(("particles", "bed"))
    assert a.digest(("particles",)) == b.digest(("particles",))
    assert a.digest(("particles",), seed=1) != a.digest(("particles",), seed=2)
