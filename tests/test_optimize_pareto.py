"""The Pareto front: the non-dominated filter against brute force, and the front of eqs. 3–4."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from optimize.pareto import nondominated, pareto_front
from tests.naive.optimize_paper import LOWER, UPPER, both


def _brute(y: np.ndarray) -> set[int]:
    keep = set()
    for i in range(len(y)):
        dominated = np.any(np.all(y <= y[i], axis=1) & np.any(y < y[i], axis=1))
        if not dominated:
            keep.add(i)
    return keep


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 40), st.just(2)),
              elements=st.integers(0, 12).map(float)))
def test_nondominated_matches_brute_force(y):
    got = nondominated(y)
    # Exact duplicates of a front point are one point on the front: compare the sets of values.
    assert {tuple(y[i]) for i in got} == {tuple(y[i]) for i in _brute(y)}
    assert np.all(np.diff(y[got, 0]) > 0) and np.all(np.diff(y[got, 1]) < 0)


@pytest.fixture(scope="module")
def front():
    return pareto_front(both, LOWER, UPPER, n_points=30)


def test_front_is_not_dominated_by_random_designs(front):
    rng = np.random.default_rng(2)
    y = both(LOWER + rng.random((100_000, 3)) * (UPPER - LOWER))
    for p in front.y:
        assert not np.any(np.all(y <= p - 1e-9, axis=1))


def test_front_ends(front):
    # Y2 (linear) is smallest at the corner a2 low, b2 high, c2 high: the desirability optimum.
    i = np.argmin(front.y[:, 1])
    np.testing.assert_allclose(front.y[i], [15.835, 12.263], atol=5e-4)
    # Y1 is smallest inside the a2 range: eq. 3 is convex in a2 with its minimum above the low level.
    j = np.argmin(front.y[:, 0])
    assert front.y[j, 0] < 15.45 and front.x[j, 0] > LOWER[0] + 0.02
    assert front.refined.sum() >= 20


def test_max_sense_flips_the_front():
    f = pareto_front(lambda x: both(x) * [1, -1], LOWER, UPPER, senses=("min", "max"), n_points=10)
    ref = pareto_front(both, LOWER, UPPER, n_points=10)
    np.testing.assert_allclose(f.y[:, 1].max(), -ref.y[:, 1].min(), atol=1e-9)
