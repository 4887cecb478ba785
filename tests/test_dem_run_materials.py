"""Table 3 materials, derived moduli, damping and the Rayleigh step (V20)."""

from __future__ import annotations

import math

import pytest

from beakplanter.errors import InputError
from dem_run import materials as mt

SOIL, STEEL = mt.TABLE3_MATERIALS


def test_youngs_from_shear():
    assert SOIL.youngs_modulus == pytest.approx(4.05e6, rel=1e-12)
    assert STEEL.youngs_modulus == pytest.approx(1.82e11, rel=1e-12)


@pytest.mark.parametrize("a,b,e_star,g_star", [
    (SOIL, SOIL, 2.3077e6, 0.45455e6),
    (SOIL, STEEL, 4.6153e6, 0.90907e6),
])
def test_effective_moduli_match_research_numbers(a, b, e_star, g_star):
    assert mt.effective_youngs(a, b) == pytest.approx(e_star, rel=1e-4)
    assert mt.effective_shear(a, b) == pytest.approx(g_star, rel=1e-4)


def test_effective_moduli_formula_by_hand():
    e = 1 / ((1 - 0.35 ** 2) / 4.05e6 + (1 - 0.3 ** 2) / 1.82e11)
    g = 1 / ((2 - 0.35) / 1.5e6 + (2 - 0.3) / 7e10)
    assert mt.effective_youngs(SOIL, STEEL) == pytest.approx(e, rel=1e-14)
    assert mt.effective_shear(STEEL, SOIL) == pytest.approx(g, rel=1e-14)


def test_damping_beta():
    assert mt.damping_beta(1.0) == 0.0
    e = 0.411
    assert mt.damping_beta(e) == pytest.approx(math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi ** 2))
    assert -1 < mt.damping_beta(0.05) < mt.damping_beta(0.5) < 0


@pytest.mark.parametrize("r_mm,expected", [(0.75, 1.082479e-4), (1.0, 1.443306e-4), (1.5, 2.164959e-4)])
def test_rayleigh_v20(r_mm, expected):
    tr = mt.rayleigh_step(r_mm * 1e-3, SOIL.density, SOIL.shear_modulus, SOIL.poisson)
    assert tr == pytest.approx(expected, rel=1e-6)


def test_time_step_report_and_limit():
    rep = mt.time_step(1.5e-3, SOIL, 0.2)
    assert rep.dt_s == pytest.approx(0.2 * 2.164959e-4, rel=1e-6)
    assert rep.radius_m == 1.5e-3 and rep.material == "soil" and rep.dt_fraction == 0.2
    with pytest.raises(InputError, match="solver.dt_fraction"):
        mt.time_step(1.5e-3, SOIL, 1.5)
    with pytest.raises(InputError, match="solver.dt_fraction"):
        mt.time_step(1.5e-3, SOIL, 0.0)
    assert mt.time_step(1.5e-3, SOIL, 1.5, max_fraction=2.0).dt_fraction == 1.5


@pytest.mark.parametrize("kwargs,key", [
    (dict(density=-1.0), "density"),
    (dict(shear_modulus=0.0), "shear_modulus"),
    (dict(poisson=0.5), "poisson"),
    (dict(poisson=-1.0), "poisson"),
])
def test_material_out_of_range(kwargs, key):
    base = dict(density=2760.0, shear_modulus=1.5e6, poisson=0.35)
    base.update(kwargs)
    with pytest.raises(InputError, match=rf"materials\.clay\.{key}"):
        mt.Material("clay", **base)


@pytest.mark.parametrize("kwargs,key", [
    (dict(restitution=0.0), "restitution"),
    (dict(restitution=1.01), "restitution"),
    (dict(friction=-0.1), "friction"),
    (dict(surface_energy=-1.0), "surface_energy"),
])
def test_interaction_out_of_range(kwargs, key):
    base = dict(surface_energy=1.0, restitution=0.5, friction=0.5, rolling_friction=0.1)
    base.update(kwargs)
    with pytest.raises(InputError, match=key):
        mt.Interaction("soil", "soil", **base)


def test_restitution_one_is_allowed():
    assert mt.Interaction("a", "b", 0.0, 1.0, 0.0, 0.0).beta == 0.0


def test_pair_arrays_symmetric_and_defaults():
    pa = mt.pair_arrays(list(mt.TABLE3_MATERIALS), list(mt.TABLE3_INTERACTIONS))
    i, j = pa.index("soil"), pa.index("steel")
    assert pa.pair_gamma[i, j] == pa.pair_gamma[j, i] == 2.027
    assert pa.pair_e[i, i] == 0.411 and pa.pair_mu_r[i, i] == 0.148
    assert pa.pair_e[j, j] == 1.0 and pa.pair_mu[j, j] == 0.0
    assert pa.E[i] == pytest.approx(4.05e6)
    with pytest.raises(InputError, match="unknown material 'glass'"):
        mt.pair_arrays(list(mt.TABLE3_MATERIALS), [mt.Interaction("soil", "glass", 0, 0.5, 0.5, 0)])


def test_coarse_grain_scales_surface_energy_only():
    cg = mt.coarse_grain(list(mt.TABLE3_INTERACTIONS), 3.0)
    assert cg[0].surface_energy == pytest.approx(3 * 4.982)
    assert cg[0].restitution == 0.411 and cg[0].friction == 0.78 and cg[0].rolling_friction == 0.148
