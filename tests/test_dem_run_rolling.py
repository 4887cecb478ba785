"""The two rolling-friction models against hand-computed torques (one step, no sliding friction) and the incline.

``edem``: each body feels mu_r F_N |arm| against its own angular velocity (limited so it never reverses it).
``relative`` (LIGGGHTS cdt): a pair exchanges mu_r F_N R* along w = omega_i - omega_j, normal part removed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dem_run.engine import Engine, EngineConfig, PairTable

E, NU, RHO, MU_R = 1e7, 0.3, 2500.0, 0.148
R1, R2 = 1e-3, 1.5e-3
DELTA = 2e-5
DT = 1e-7


def two_spheres(rolling, omega0, omega1, r2=R2):
    pairs = PairTable.from_materials(density=[RHO], E=[E], nu=[NU], pair_gamma=[[0.0]], pair_e=[[0.5]],
                                     pair_mu=[[0.0]], pair_mu_r=[[MU_R]])
    cfg = EngineConfig(dt=DT, gravity=(0, 0, 0), contact="hertz-mindlin", rolling=rolling,
                       domain_lo=(-1, -1, -1), domain_hi=(1, 1, 1))
    pos = [[0.0, 0.0, 0.0], [R1 + r2 - DELTA, 0.0, 0.0]]
    eng = Engine(cfg, pairs, body_pos=pos, body_scale=[R1, r2], body_omega=[omega0, omega1])
    return eng


def torque_after_one_step(eng):
    b0 = eng.bodies()
    eng.run(1)
    b1 = eng.bodies()
    return b0["inertia"] * (b1["omega"] - b0["omega"]) / DT  # spheres: isotropic inertia


def hertz_force(r2=R2):
    e_star = 1.0 / (2 * (1 - NU**2) / E)
    r_star = R1 * r2 / (R1 + r2)
    return 4.0 / 3.0 * e_star * math.sqrt(r_star) * DELTA**1.5, r_star


@pytest.mark.parametrize("rolling", ["edem", "relative"])
def test_one_spinning_sphere(rolling):
    w = 50.0
    tq = torque_after_one_step(two_spheres(rolling, (0, 0, w), (0, 0, 0)))
    fn, r_star = hertz_force()
    if rolling == "relative":
        expect0 = -MU_R * fn * r_star
        expect1 = +MU_R * fn * r_star  # the partner is dragged along
    else:
        expect0 = -MU_R * fn * (R1 - DELTA / 2)
        expect1 = 0.0  # it does not rotate: no rolling torque of its own
    assert tq[0, 2] == pytest.approx(expect0, rel=1e-6)
    assert tq[1, 2] == pytest.approx(expect1, rel=1e-6, abs=1e-12 * abs(expect0))
    assert np.abs(tq[:, :2]).max() < 1e-9 * abs(expect0)


def test_co_rotating_pair_feels_no_relative_rolling():
    # equal radii, so that both angular velocities are bit-identical after the L = I omega round trip: the cdt
    # torque has full size along w/|w| for any w != 0, even one of rounding size (LIGGGHTS' model, as it is)
    w = (0.0, 30.0, 40.0)
    tq = torque_after_one_step(two_spheres("relative", w, w, r2=R1))
    assert np.abs(tq).max() == 0.0
    fn, _ = hertz_force(r2=R1)
    tq = torque_after_one_step(two_spheres("edem", w, w, r2=R1))
    # EDEM's rule is not frame-indifferent: two spheres spinning alike are both braked, each along its own omega
    u = np.asarray(w) / np.linalg.norm(w)
    np.testing.assert_allclose(tq[0], -MU_R * fn * (R1 - DELTA / 2) * u, rtol=1e-6)
    np.testing.assert_allclose(tq[1], -MU_R * fn * (R1 - DELTA / 2) * u, rtol=1e-6)


def test_spin_about_the_normal_has_no_relative_rolling_torque():
    tq = torque_after_one_step(two_spheres("relative", (80.0, 0, 0), (0, 0, 0)))
    assert np.abs(tq).max() == 0.0


def test_relative_torque_drops_the_normal_component():
    fn, r_star = hertz_force()
    w = np.array([30.0, 0.0, 40.0])  # 3/5 along the normal x, 4/5 across it
    tq = torque_after_one_step(two_spheres("relative", w, (0, 0, 0)))
    np.testing.assert_allclose(tq[0], [0.0, 0.0, -MU_R * fn * r_star * 0.8], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(tq[1], -tq[0], rtol=1e-12)


@pytest.mark.parametrize("surface", ["plane", "mesh"])
@pytest.mark.parametrize("mu_r, theta, a_ref", [(0.148, 20.0, 1.4221), (0.015, 10.0, 1.1133)])
def test_relative_rolling_on_incline_matches_the_wall_formula(mu_r, theta, a_ref, surface):
    # on a wall both models give mu_r F_N |arm| against omega: the rolling deceleration is the same analytic value
    th = math.radians(theta)
    r = 1e-3
    pairs = PairTable.from_materials(density=[2500.0, 1000.0], E=[1e8, 1e8], nu=[0.3, 0.3],
                                     pair_gamma=[[0.0, 0.0], [0.0, 0.0]], pair_e=[[0.5, 0.5], [0.5, 1.0]],
                                     pair_mu=[[0.78, 0.78], [0.78, 0.0]], pair_mu_r=[[mu_r, mu_r], [mu_r, 0.0]])
    g = 9.81
    cfg = EngineConfig(dt=2e-6, gravity=(g * math.sin(th), 0, -g * math.cos(th)), domain_lo=(-10, -10, -10),
                       domain_hi=(10, 10, 10), rolling="relative")
    if surface == "plane":
        eng = Engine(cfg, pairs, body_pos=[[0, 0, r - 1e-7]], body_scale=[r], planes=[((0, 0, 0), (0, 0, 1), 1)])
    else:  # a finely split flat mesh: the rolling torque of a mesh contact follows the same rule
        g_ = np.linspace(-0.05, 0.05, 11)
        X, Y = np.meshgrid(g_, g_, indexing="ij")
        verts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
        tris = [[i * 11 + j, (i + 1) * 11 + j, (i + 1) * 11 + j + 1] for i in range(10) for j in range(10)]
        tris += [[i * 11 + j, (i + 1) * 11 + j + 1, i * 11 + j + 1] for i in range(10) for j in range(10)]
        mesh = (verts, np.array(tris), 1, [0.0], [[0.0, 0.0, 0.0]])
        eng = Engine(cfg, pairs, body_pos=[[0, 0, r - 1e-7]], body_scale=[r], meshes=[mesh])
    n1 = int(0.025 / cfg.dt)
    eng.run(n1)
    v1 = eng.bodies()["vel"][0, 0]
    eng.run(n1)
    v2 = eng.bodies()["vel"][0, 0]
    assert (v2 - v1) / (n1 * cfg.dt) == pytest.approx(a_ref, rel=1e-2)


def test_unknown_rolling_model_is_refused():
    from beakplanter.errors import InputError

    with pytest.raises(InputError, match="rolling"):
        two_spheres("cdt", (0, 0, 0), (0, 0, 0))
