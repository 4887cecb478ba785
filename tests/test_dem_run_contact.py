"""Contact kernel vs the pure-Python reference (hypothesis), V9 tangential spring and Coulomb cap, friction limits."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dem_run.engine import restitution_beta
from dem_run.kernels import contact as kc
from tests.naive import dem_contact as ref

unit = st.floats(-1.0, 1.0)


def kernel(model, flimit, dt, n, delta, vr, R, m, E, G, g, beta, mu, xi0, a0=0.0, touched=0):
    xi = np.array([xi0], float)
    ha = np.array([a0])
    hf = np.array([touched], np.int64)
    fx, fy, fz, fN, act = kc.contact_force(model, flimit, dt, n[0], n[1], n[2], delta, vr[0], vr[1], vr[2], R, m,
                                           E, G, g, beta, mu, xi, 0, ha, hf)
    return np.array([fx, fy, fz]), fN, act, xi[0], ha[0], hf[0]


@settings(max_examples=300, deadline=None)
@given(model=st.sampled_from([0, 1, 2]), flimit=st.sampled_from([0, 1, 2]), d_rel=st.floats(-0.09, 0.2),
       n=st.tuples(unit, unit, unit).filter(lambda v: 0.1 < np.linalg.norm(v)),
       vr=st.tuples(unit, unit, unit), xi=st.tuples(unit, unit, unit), e=st.floats(0.05, 1.0),
       mu=st.floats(0.0, 1.0), touched=st.sampled_from([0, 1]), warm=st.booleans())
def test_kernel_matches_reference(model, flimit, d_rel, n, vr, xi, e, mu, touched, warm):
    R, m, E, G, g, dt = 3.75e-4, 2.4e-6, 2.3e6, 4.5e5, 4.982, 1e-6
    # a Hertz contact radius of ~1e-11 m makes xi = -eta v_t / S_t amplify round-off of v_t without bound
    assume(model != 1 or not 0 < d_rel < 1e-8)
    n = np.array(n) / np.linalg.norm(n)
    delta = d_rel * 3.75e-4
    xi0 = np.array(xi) * 1e-5
    vr = np.array(vr) * 0.5
    beta = float(restitution_beta(e))
    a_warm = ref.jkr_radius_bisect(delta * 0.9, R, E, g) if warm and delta > -20e-6 else 0.0
    f, fN, act, xi1, a1, t1 = kernel(model, flimit, dt, n, delta, vr, R, m, E, G, g, beta, mu, xi0, a_warm, touched)
    fr, fNr, actr, xir, tr = ref.contact_ref(model, flimit, dt, n, delta, vr, R, m, E, G, g, beta, mu, xi0, touched)
    assert act == actr
    assert t1 == tr
    scale = max(np.linalg.norm(fr), 1e-9)
    np.testing.assert_allclose(f, fr, rtol=0, atol=1e-8 * scale)
    assert fN == pytest.approx(fNr, rel=1e-8, abs=1e-15)
    np.testing.assert_allclose(xi1, xir, rtol=0, atol=1e-9 * np.linalg.norm(xir) + 1e-18)  # 1e-18 m: round-off


def test_v9_tangential_spring_and_cap():
    # soil-soil r = 0.75 mm, Hertz-Mindlin: S_t = 8 G* sqrt(R* delta) = 429.9 N/m at delta = 37.27 um
    R, G, E, m = 3.75e-4, 4.5455e5, 2.3077e6, 2.4386e-6
    delta = 37.27e-6
    n = np.array([0.0, 0.0, 1.0])
    st_ = 8 * G * math.sqrt(R * delta)
    assert st_ == pytest.approx(429.9, abs=0.1)
    # impose 1 um of tangential displacement in one step, no damping (e = 1)
    dt = 1e-3
    f, fN, act, xi, _, _ = kernel(1, 2, dt, n, delta, [1e-3, 0, 0], R, m, E, G, 0.0, 0.0, 10.0, [0, 0, 0])
    assert abs(f[0]) == pytest.approx(4.299e-4, rel=1e-3)
    assert abs(f[0]) == pytest.approx(st_ * 1e-6, rel=1e-6)
    # 1 mm with mu = 0.78 and F_n = 10 mN (choose delta so that the Hertz force is 10 mN): capped at 7.8 mN
    d10 = (0.01 / (4 / 3 * E * math.sqrt(R))) ** (2 / 3)
    f, fN, act, xi, _, _ = kernel(1, 2, 1.0, n, d10, [1e-3, 0, 0], R, m, E, G, 0.0, 0.0, 0.78, [0, 0, 0])
    assert fN == pytest.approx(0.01, rel=1e-12)
    assert math.hypot(f[0], f[1]) == pytest.approx(7.8e-3, rel=1e-12)
    # the spring is rescaled so that S_t |xi| equals the cap
    st10 = 8 * G * math.sqrt(R * d10)
    assert st10 * np.linalg.norm(xi) == pytest.approx(7.8e-3, rel=1e-12)
    # JKR-a variant: S_t = 8 G* a with a = 204.76 um at the zero-load overlap
    a0 = (9 * math.pi * 4.982 * R * R / E) ** (1 / 3)
    assert 8 * G * a0 == pytest.approx(744.6, abs=0.5)


def test_friction_limits_at_zero_net_load():
    # at the JKR zero-force point the three limits are 12, 6 and 0 pi gamma R* (times mu)
    R, E, G, g, m = 3.75e-4, 2.3077e6, 4.5455e5, 4.982, 2.4e-6
    a0 = (9 * math.pi * g * R * R / E) ** (1 / 3)
    d0 = a0 * a0 / (3 * R)
    n = np.array([1.0, 0, 0])
    unit_f = math.pi * g * R
    got = [kernel(0, fl, 1e-6, n, d0, [0, 0, 0], R, m, E, G, g, 0.0, 0.5, [0, 0, 0])[1] / unit_f for fl in range(3)]
    assert got == pytest.approx([12.0, 6.0, 0.0], abs=1e-6)


def test_history_reset_when_contact_lost():
    R, E, G, g = 3.75e-4, 2.3e6, 4.5e5, 4.982
    dc = kc.jkr_delta_c(R, E, g)
    f, fN, act, xi, a, t = kernel(0, 0, 1e-6, np.array([0, 0, 1.0]), dc * 1.01, [0, 0, 0], R, 1e-6, E, G, g, 0.0,
                                  0.5, [1e-6, 0, 0], 1e-4, 1)
    assert not act and np.all(xi == 0) and a == 0 and t == 0 and np.all(f == 0)


def test_damping_reproduces_restitution_in_isolation():
    """Realised restitution of a single Hertz contact integrated with tiny steps equals e (no clamp)."""
    R, m, E = 2.5e-3, 2.6e-4, 1.5e11
    for e in (0.3, 0.6, 0.9):
        beta = float(restitution_beta(e))
        x, v, dt = 0.0, -1.0, 2e-9
        xi = np.zeros((1, 3))
        ha = np.zeros(1)
        hf = np.zeros(1, np.int64)
        while True:
            fz = kc.contact_force(1, 0, dt, 0.0, 0.0, 1.0, -x, 0.0, 0.0, v, R, m, E, E, 0.0, beta, 0.0, xi, 0, ha,
                                  hf)[2]
            v += fz / m * dt
            x += v * dt
            if x > 0 and v > 0:
                break
        assert v == pytest.approx(e, abs=2e-3)
