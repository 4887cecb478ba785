"""The search: the paper's eqs. 3–4 optimum, its D = 1 plateau, and agreement with a dense grid and plain DE."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import differential_evolution

from optimize.desirability import Desirability, default_goal
from optimize.pareto import pareto_front
from optimize.search import grid_maximum, grid_points, maximize
from tests.naive.optimize_paper import LOWER, UPPER, Y1_OBS, Y2_OBS, both

CORNER = np.array([0.3048, 0.3532, 0.1861])


def paper_desirability(limits1=None, limits2=None) -> Desirability:
    return Desirability((default_goal("Y1", "min", Y1_OBS, limits=limits1),
                         default_goal("Y2", "min", Y2_OBS, limits=limits2)))


def objective(desir):
    return (lambda x: desir(both(x))), (lambda x: desir.extended(both(x)))


@pytest.fixture(scope="module")
def paper_result():
    f, t = objective(paper_desirability())
    return maximize(f, LOWER, UPPER, tiebreak=t, seed=0)


def test_paper_equations_give_the_corner_with_d_one(paper_result):
    best = paper_result.best
    np.testing.assert_allclose(best.x, CORNER, atol=1e-7)
    assert best.value == pytest.approx(1.0, abs=1e-12)
    y = both(best.x[None])[0]
    assert y[0] == pytest.approx(15.835, abs=5e-4) and y[1] == pytest.approx(12.263, abs=5e-4)
    assert sorted(best.on_boundary) == [(0, "low"), (1, "high"), (2, "high")]


def test_plateau_is_reported_with_its_extent(paper_result):
    p = paper_result.plateau
    assert p is not None and p.level == pytest.approx(1.0)
    # Independent Monte Carlo of the set {D = 1}: about 0.03 % of the box.
    rng = np.random.default_rng(7)
    x = LOWER + rng.random((400_000, 3)) * (UPPER - LOWER)
    f, _ = objective(paper_desirability())
    inside = x[f(x) >= 1 - 1e-9]
    mc_fraction = len(inside) / len(x)
    assert 1e-4 < mc_fraction < 1e-3
    assert p.fraction == pytest.approx(mc_fraction, rel=0.3)
    # The sampled bounding box contains the Monte Carlo plateau points (to sampling resolution).
    span = UPPER - LOWER
    assert np.all(inside.min(axis=0) >= p.lower - 0.01 * span)
    assert np.all(inside.max(axis=0) <= p.upper + 0.01 * span)
    np.testing.assert_allclose(p.upper[[1, 2]], CORNER[[1, 2]], atol=1e-3 * span[[1, 2]].max())
    assert p.lower[0] == pytest.approx(LOWER[0], abs=1e-3 * span[0])
    # Centroid and closest-to-centre point are on the plateau, and inside the box.
    assert p.centroid_value == pytest.approx(1.0)
    assert f(p.closest_to_centre[None])[0] == pytest.approx(1.0)
    assert np.all((p.centroid > LOWER) & (p.centroid < UPPER))


def test_plateau_is_one_solution_not_many(paper_result):
    values = [s.value for s in paper_result.solutions]
    assert values == sorted(values, reverse=True)
    assert sum(v >= 1 - 1e-9 for v in values) == 1
    assert paper_result.solutions[0].source == "plateau"


def test_corner_is_found_without_a_start_there():
    f, t = objective(paper_desirability())
    res = maximize(f, LOWER, UPPER, tiebreak=t, grid_levels=0, n_starts=12, de=False, seed=3)
    np.testing.assert_allclose(res.best.x, CORNER, atol=1e-6)


def test_agrees_with_dense_grid_and_plain_de(paper_result):
    f, _ = objective(paper_desirability())
    gx, gv, share = grid_maximum(f, LOWER, UPPER, 41)
    assert gv == pytest.approx(1.0) and paper_result.best.value >= gv - 1e-12
    assert 0 < share < 0.01  # the grid sees the plateau too: more than one grid point, a small share
    de = differential_evolution(lambda u: -f((LOWER + u * (UPPER - LOWER))[None])[0], [(0, 1)] * 3, seed=1,
                                tol=1e-10)
    assert -de.fun == pytest.approx(1.0)
    assert paper_result.de is not None and paper_result.de.value == pytest.approx(1.0)


@pytest.mark.parametrize("limits1, limits2", [((14.0, 35.11), (11.0, 21.24)), ((15.0, 25.0), (12.0, 14.0))])
def test_strict_optimum_matches_grid_and_de(limits1, limits2):
    # Tighter lower limits than anything reachable: D < 1, a unique optimum, no plateau.
    desir = paper_desirability(limits1, limits2)
    f, t = objective(desir)
    res = maximize(f, LOWER, UPPER, tiebreak=t, seed=0)
    assert res.plateau is None and 0 < res.best.value < 1
    gx, gv, _ = grid_maximum(f, LOWER, UPPER, 61)
    assert res.best.value >= gv - 1e-12
    spacing = (UPPER - LOWER) / 60
    assert np.all(np.abs(res.best.x - gx) <= 2 * spacing)
    de = differential_evolution(lambda u: -f((LOWER + u * (UPPER - LOWER))[None])[0], [(0, 1)] * 3, seed=5,
                                tol=1e-12, polish=True)
    assert res.best.value >= -de.fun - 1e-9
    np.testing.assert_allclose(res.best.x, LOWER + de.x * (UPPER - LOWER), atol=1e-3 * (UPPER - LOWER).max())


def test_paper_optimum_is_dominated_within_the_box():
    # doe.md §3: at Y2 <= 12.40 the smallest reachable Y1 is about 15.73 < 16.14, so no minimize-both
    # desirability can choose (16.14 N, 12.40 g).
    from scipy.optimize import minimize

    from tests.naive.optimize_paper import y1, y2

    con = minimize(y1, (LOWER + UPPER) / 2, method="SLSQP", bounds=list(zip(LOWER, UPPER, strict=True)),
                   constraints=[{"type": "ineq", "fun": lambda x: 12.40 - y2(x)}], options={"ftol": 1e-14})
    assert con.fun == pytest.approx(15.729, abs=1e-3) and con.fun < 16.14
    front = pareto_front(both, LOWER, UPPER, n_points=60)
    on_side = front.y[front.y[:, 1] <= 12.40, 0]
    assert on_side.min() >= con.fun - 1e-6  # the front never beats the true constrained minimum
    assert on_side.min() < 16.14 and on_side.min() - con.fun < 0.05


def test_unique_interior_maximum_no_plateau_no_boundary():
    c = np.array([0.3, -0.2])
    res = maximize(lambda x: -np.sum((x - c) ** 2, axis=-1), [-1, -1], [1, 1], seed=0)
    np.testing.assert_allclose(res.best.x, c, atol=1e-5)
    assert res.plateau is None and res.best.on_boundary == []


def test_two_peaks_are_listed_best_first():
    def two(x):
        return (np.exp(-np.sum((x - 0.25) ** 2, axis=-1) / 0.01)
                + 0.6 * np.exp(-np.sum((x - 0.75) ** 2, axis=-1) / 0.01))

    res = maximize(two, [0, 0], [1, 1], seed=0)
    assert len(res.solutions) >= 2
    np.testing.assert_allclose(res.solutions[0].x, [0.25, 0.25], atol=1e-3)
    np.testing.assert_allclose(res.solutions[1].x, [0.75, 0.75], atol=1e-3)
    assert res.solutions[0].value > res.solutions[1].value


def test_grid_points_cover_corners():
    pts = grid_points([0, 10], [1, 20], 3)
    assert pts.shape == (9, 2) and [0, 10] in pts.tolist() and [1, 20] in pts.tolist()


def test_seed_makes_it_reproducible():
    f, t = objective(paper_desirability((15.0, 25.0), (12.0, 14.0)))
    a = maximize(f, LOWER, UPPER, tiebreak=t, seed=11)
    b = maximize(f, LOWER, UPPER, tiebreak=t, seed=11)
    np.testing.assert_array_equal(a.best.x, b.best.x)
    assert a.n_evaluations == b.n_evaluations


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_random_concave_quadratics_match_a_grid(seed):
    # max of -(x - c)' A (x - c) over a box: inside or on the faces, depending on where c falls.
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 4))
    m = rng.normal(size=(k, k))
    a = m @ m.T + 0.1 * np.eye(k)
    c = rng.uniform(-1.5, 1.5, k)

    def f(x):
        d = x - c
        return -np.einsum("...i,ij,...j->...", d, a, d)

    lo, hi = -np.ones(k), np.ones(k)
    res = maximize(f, lo, hi, n_starts=4, de=False, seed=seed)
    _, gv, _ = grid_maximum(f, lo, hi, 41 if k == 3 else 101)
    assert res.best.value >= gv - 1e-9
    assert res.plateau is None
    if np.all(np.abs(c) < 0.99):  # an interior maximum: found, and not flagged as on the boundary
        np.testing.assert_allclose(res.best.x, c, atol=1e-4)
        assert res.best.on_boundary == []
    elif np.any(np.abs(c) > 1):  # the unconstrained maximum is outside: the box maximum is on a face
        assert res.best.on_boundary != []
