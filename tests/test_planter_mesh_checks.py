"""planter-mesh refuses invalid bodies with one line naming the parameter, and writes nothing."""

from __future__ import annotations

import re

import pytest

from planter_mesh.cli import cli
from planter_mesh.mesh import Resolution, make_planter
from planter_mesh.profile import Geometry, GeometryError, Profile
from tests.helpers import invoke

S1 = (0.9851, 0.9078, 0.4116, 0.30348, 0.2880, 0.1851)
ANY = r"(a1|b1|c1|a2|b2|c2)"

BAD = [
    # (why, params, what the message must say, the parameter it must name)
    ("zero width c2", (*S1[:5], 0.0), r"c2=0: a Gaussian width must be > 0", r"c2"),
    ("negative width c1", (0.9851, 0.9078, -0.41, *S1[3:]), r"c1=-0.41: a Gaussian width", r"c1"),
    ("negative height a2", (*S1[:3], -0.5, 0.288, 0.1), r"a2=-0.5: a Gaussian height", r"a2"),
    ("falls below the tip", (*S1[:3], 0.9, -0.1, 0.1), r"negative or zero half-width", r"(a2|b2|c2)"),
    ("tight bump folds the wall", (*S1[:3], 0.6, 0.3, 0.02), r"inner wall would self-intersect", r"(a2|c2)"),
    ("waist near the rim", (1.0, 1.0, 0.08, 0.5, 0.6, 0.15), r"plug .* cannot enter the cavity", ANY),
    ("falls from the tip", (0.5, 0.0, 0.3, 0.0, 0.5, 0.1), r"does not rise from the tip", ANY),
]


@pytest.mark.parametrize("why,params,message,name", BAD, ids=[b[0] for b in BAD])
def test_invalid_profiles_are_refused_naming_the_parameter(tmp_path, why, params, message, name):
    out = tmp_path / "p.stl"
    info = tmp_path / "p.json"
    code, stdout, stderr = invoke(cli, "planter-mesh", ["--params", ",".join(map(str, params)), "-o", str(out),
                                                        "--info", str(info), "--valves", str(tmp_path / "v")])
    assert code == 1, stderr
    assert stderr.count("\n") == 1 and stderr.startswith("planter-mesh: error: "), stderr
    assert re.search(message, stderr), stderr
    if name:
        assert re.search(rf"\b{name}\b", stderr), stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no STL, no info, no valves, no temp files


@pytest.mark.parametrize("args,message,flag", [
    (["--conventional", "--wall", "60"], r"wall leaves no cavity", "--wall"),
    (["--conventional", "--bill-length", "300"], r"longer than --height", "--bill-length"),
    (["--conventional", "--max-edge", "200"], r"mesh is too coarse", "--max-edge"),
    (["--conventional", "--max-edge", "1.5"], r"not longer than the 2 mm wall", "--max-edge"),
])
def test_invalid_flags_are_refused_naming_the_flag(tmp_path, args, message, flag):
    out = tmp_path / "p.stl"
    code, _, stderr = invoke(cli, "planter-mesh", [*args, "-o", str(out)])
    assert code == 1 and stderr.count("\n") == 1, stderr
    assert re.search(message, stderr) and flag in stderr, stderr
    assert not out.exists()


def test_library_raises_geometry_error():
    with pytest.raises(GeometryError, match="c2"):
        make_planter(Profile.from_flat((*S1[:5], -1.0)), Geometry(), Resolution.make())


def test_a_valid_but_unusual_design_is_built():
    # A hump higher than the base rise: the wall turns vertical after the hump (hold after the peak).
    p = make_planter(Profile.from_flat((0.5, 0.95, 0.3, 0.9, 0.35, 0.15)), Geometry(), Resolution.make())
    assert p.shape.zeta_peak < 0.5 and p.wall_thickness_mm["min"] > 1.95


def test_design_rows_must_give_every_term():
    from beakplanter.errors import InputError

    with pytest.raises(InputError, match="missing a1, b1, c1"):
        Profile.from_parameters({"a2": 0.3, "b2": 0.3, "c2": 0.15}, where="bbd.csv run 1")
    with pytest.raises(InputError, match="missing c2"):
        Profile.from_parameters({"a1": 1, "b1": 0.9, "c1": 0.4, "a2": 0.3, "b2": 0.3}, where="t")
