"""EDEM JKR law: contact radius vs bisection, the closed-form landmarks (V10), the P1 table, gamma = 0 -> Hertz."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dem_run.kernels import contact as kc
from tests.naive import dem_contact as ref

# reference pair P1 (soil-soil, r = 0.75 mm) and P2 (soil sphere on steel), validation cases section B
G_SOIL, NU_SOIL, NU_STEEL, G_STEEL = 1.5e6, 0.35, 0.3, 70e9
E_SOIL = 2 * G_SOIL * (1 + NU_SOIL)
E_STEEL = 2 * G_STEEL * (1 + NU_STEEL)
ES_SS = 1 / (2 * (1 - NU_SOIL**2) / E_SOIL)
ES_SW = 1 / ((1 - NU_SOIL**2) / E_SOIL + (1 - NU_STEEL**2) / E_STEEL)
P1 = dict(R=3.75e-4, E=ES_SS, g=4.982)
P2 = dict(R=7.5e-4, E=ES_SW, g=2.027)


def units(R, E, g):
    u = (math.pi * g / E) ** (2 / 3) * R ** (1 / 3)
    return u, math.pi * g * R


def force(delta, R, E, g, model=0):
    act, a, f, frep, _ = kc.normal_law(model, delta, R, E, g, 0.0, 0)
    return act, a, f, frep


@pytest.mark.parametrize("p", [P1, P2, dict(R=1e-2, E=1e9, g=0.1)])
@pytest.mark.parametrize(
    "d_u, f_unit",
    [(1.442250, 0.0), (0.0, -2.666667), (-0.572357, -3.0), (-1.186429 + 1e-7, -1.832177)],
)
def test_landmarks_dimensionless(p, d_u, f_unit):
    u, funit = units(**p)
    act, a, f, _ = force(d_u * u, **p)
    assert act
    assert f / funit == pytest.approx(f_unit, abs=2e-5)


def test_cutoff_and_zero_load_radius():
    u, funit = units(**P1)
    R, E, g = P1["R"], P1["E"], P1["g"]
    dc = kc.jkr_delta_c(R, E, g)
    assert dc / u == pytest.approx(-1.186429, abs=1e-6)
    assert dc == pytest.approx(-30.655e-6, abs=0.01e-6)
    assert not force(dc - 1e-12, **P1)[0]
    assert force(dc + 1e-12, **P1)[0]
    # zero force at a0 = (9 pi g R^2/E)^(1/3), delta0 = a0^2/(3R)
    a0 = (9 * math.pi * g * R * R / E) ** (1 / 3)
    act, a, f, _ = force(a0 * a0 / (3 * R), **P1)
    assert a == pytest.approx(a0, rel=1e-12)
    assert abs(f) < 1e-12 * funit
    assert kc.jkr_delta_c(P2["R"], P2["E"], P2["g"]) == pytest.approx(-13.36e-6, abs=0.01e-6)


# V10, P1 in SI: delta [um] -> a [um], F_JKR [mN], repulsive part [mN]
P1_TABLE = [(-30.652, 67.28, -10.767, 2.499), (-20.0, 116.57, -17.258, 12.997), (-14.790, 128.98, -17.608, 17.607),
            (-10.0, 138.78, -17.371, 21.931), (0.0, 156.26, -15.651, 31.303), (10.0, 171.19, -12.681, 41.164),
            (50.0, 218.18, 7.742, 85.212), (100.0, 263.02, 46.747, 149.288), (200.0, 332.60, 156.070, 301.886)]


@pytest.mark.parametrize("d_um, a_um, f_mn, frep_mn", P1_TABLE)
def test_p1_table(d_um, a_um, f_mn, frep_mn):
    act, a, f, frep = force(d_um * 1e-6, **P1)
    assert a * 1e6 == pytest.approx(a_um, abs=0.006)
    assert f * 1e3 == pytest.approx(f_mn, abs=0.0006)
    assert frep * 1e3 == pytest.approx(frep_mn, abs=0.0006)


@settings(max_examples=200, deadline=None)
@given(d_u=st.floats(-1.18642, 500.0), warm=st.floats(0.0, 3.0), logR=st.floats(-5, -1), logg=st.floats(-2, 1))
def test_root_matches_bisection_and_stops_at_round_off(d_u, warm, logR, logg):
    R, g, E = 10**logR, 10**logg, 2.3e6
    u, _ = units(R, E, g)
    delta = d_u * u
    a_ref = ref.jkr_radius_bisect(delta, R, E, g)
    # warm starts anywhere (even left of the root, or below the turning point) must converge to the stable root
    a = kc.jkr_radius(delta, R, E, g, warm * a_ref)
    assert a == pytest.approx(a_ref, rel=1e-9)
    # the loop (Halley, Newton far from the root) stops on its predicted error, without an extra iteration:
    # one more Newton step from the returned root must not move it beyond round-off
    k = math.sqrt(4.0 * math.pi * g / E)
    s = kc.jkr_sqrt_radius(delta, R, k, warm * a_ref)
    f = s**4 / R - k * s - delta
    fp = 4.0 * s**3 / R - k
    assert fp > 0.0
    assert abs(f / fp) <= 1e-13 * s


def test_gamma_zero_is_hertz():
    R, E = 1e-3, 1e8
    for d in (1e-7, 1e-6, 1e-5):
        for model in (0, 1, 2):
            act, a, f, frep, _ = kc.normal_law(model, d, R, E, 0.0, 0.0, 0)
            assert f == pytest.approx(4 / 3 * E * math.sqrt(R) * d**1.5, rel=1e-14)
        assert not kc.normal_law(0, -1e-9, R, E, 0.0, 0.0, 0)[0]


def test_hysteretic_attraction_only_after_touch():
    R, E, g = P1["R"], P1["E"], P1["g"]
    u, funit = units(R, E, g)
    # approaching at negative overlap: no force until touch
    assert not kc.normal_law(2, -0.1 * u, R, E, g, 0.0, 0)[0]
    # after touching, the curve is followed down to delta_min = -1.190551 u (beyond EDEM's delta_c)
    dm = kc.jkr_delta_min(R, E, g)
    assert dm / u == pytest.approx(-1.190551, abs=1e-6)
    act, a, f, _, touched = kc.normal_law(2, dm * 0.9999, R, E, g, 0.0, 1)
    assert act and touched == 1
    assert f / funit == pytest.approx(-5 / 3, abs=0.05)  # steep near the turning point
    assert not kc.normal_law(2, dm * 1.0001, R, E, g, 0.0, 1)[0]


def test_reference_agrees_on_landmarks():
    """The naive reference (bisection) agrees with the closed-form table too: it is a valid oracle."""
    for d_um, a_um, f_mn, _ in P1_TABLE:
        act, a, f, _, _ = ref.normal_ref(0, d_um * 1e-6, P1["R"], P1["E"], P1["g"], 0)
        assert a * 1e6 == pytest.approx(a_um, abs=0.006)
        assert f * 1e3 == pytest.approx(f_mn, abs=0.0006)
    assert np.isfinite(ref.jkr_constants(**P1)[0])
