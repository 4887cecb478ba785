"""Derringer–Suich desirability: the ramps, the weighted geometric mean, Design-Expert defaults, bad goals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from beakplanter.errors import InputError
from optimize.desirability import Desirability, Goal, default_goal
from tests.naive.optimize_paper import Y1_OBS, Y2_OBS


def test_minimize_ramp_and_clip():
    g = Goal("Y1", "min", 10.0, 20.0)
    np.testing.assert_allclose(g.individual([5, 10, 12.5, 15, 20, 25]), [1, 1, 0.75, 0.5, 0, 0])


def test_maximize_ramp_with_weight():
    g = Goal("Y", "max", 0.0, 4.0, weight=2.0)
    np.testing.assert_allclose(g.individual([-1, 0, 1, 2, 4, 9]), [0, 0, 1 / 16, 1 / 4, 1, 1])


def test_target_two_sided_with_two_weights():
    g = Goal("Y", "target", 0.0, 10.0, target=4.0, weight=1.0, weight_high=0.5)
    d = g.individual([-1, 0, 2, 4, 7, 10, 11])
    np.testing.assert_allclose(d, [0, 0, 0.5, 1, math.sqrt(0.5), 0, 0])


def test_range_is_an_indicator():
    g = Goal("Y", "range", 1.0, 2.0)
    np.testing.assert_array_equal(g.individual([0.5, 1.0, 1.5, 2.0, 2.5]), [0, 1, 1, 1, 0])


def test_extended_exceeds_one_beyond_the_limit_only():
    g = Goal("Y1", "min", 10.0, 20.0)
    np.testing.assert_allclose(g.extended([5, 15, 25]), [1.5, 0.5, 0.0])
    assert g.individual(5)[()] == 1.0


def test_overall_is_importance_weighted_geometric_mean():
    dset = Desirability((Goal("A", "min", 0, 1, importance=1), Goal("B", "min", 0, 1, importance=3)))
    y = np.array([[0.75, 0.5]])  # d = 0.25, 0.5
    expected = (0.25 ** 1 * 0.5 ** 3) ** (1 / 4)
    np.testing.assert_allclose(dset(y), [expected])
    equal = Desirability((Goal("A", "min", 0, 1), Goal("B", "min", 0, 1)))
    np.testing.assert_allclose(equal(y), [math.sqrt(0.25 * 0.5)])  # the paper's eq. 6


def test_any_zero_desirability_gives_zero():
    dset = Desirability((Goal("A", "min", 0, 1), Goal("B", "min", 0, 1)))
    np.testing.assert_array_equal(dset(np.array([[2.0, 0.0], [0.0, 0.0]])), [0.0, 1.0])


def test_design_expert_default_limits_are_observed_min_max():
    g1 = default_goal("Y1", "min", Y1_OBS)
    g2 = default_goal("Y2", "min", Y2_OBS)
    assert (g1.low, g1.high) == (17.65, 35.11)  # the paper: "ranged from 17.65 N to 35.11 N"
    assert (g2.low, g2.high) == (12.48, 21.24)
    assert g1.weight == 1.0 and g1.importance == g2.importance


def test_paper_predicted_point_has_d_one_under_default_limits():
    # The paper's predicted optimum (16.14 N, 12.40 g) is below both observed minima: D = 1, not 0.893.
    dset = Desirability((default_goal("Y1", "min", Y1_OBS), default_goal("Y2", "min", Y2_OBS)))
    assert dset(np.array([16.14, 12.40]))[()] == 1.0


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(kind="min", low=20.0, high=10.0), "lower limit 20 is not below upper limit 10"),
    (dict(kind="min", low=5.0, high=5.0), "lower limit 5 is not below upper limit 5"),
    (dict(kind="sideways", low=0.0, high=1.0), "unknown goal 'sideways'"),
    (dict(kind="target", low=0.0, high=1.0), "needs a finite target"),
    (dict(kind="target", low=0.0, high=1.0, target=1.5), "not strictly inside"),
    (dict(kind="min", low=0.0, high=1.0, weight=0.0), "weight 0 must be a positive number"),
    (dict(kind="min", low=0.0, high=1.0, importance=-1.0), "importance -1 must be a positive number"),
    (dict(kind="min", low=float("nan"), high=1.0), "not a finite number"),
])
def test_bad_goals_are_one_line_errors_naming_the_response(kwargs, fragment):
    with pytest.raises(InputError) as info:
        Goal("Y1", **kwargs)
    msg = str(info.value)
    assert fragment in msg and msg.startswith("Y1: ") and "\n" not in msg


def test_collapsed_observed_range_is_an_error():
    with pytest.raises(InputError, match="collapse"):
        default_goal("Y1", "min", [3.0, 3.0, 3.0])


def test_duplicate_and_missing_goals_are_errors():
    with pytest.raises(InputError, match="more than once"):
        Desirability((Goal("A", "min", 0, 1), Goal("A", "max", 0, 1)))
    with pytest.raises(InputError, match="no goals"):
        Desirability(())


@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(0.1, 10), st.sampled_from(["min", "max"]),
       st.floats(-100, 100))
def test_ramps_are_bounded_and_monotone(a, b, w, kind, y):
    lo, hi = min(a, b), max(a, b)
    assume(hi - lo >= 1e-6)
    g = Goal("Y", kind, lo, hi, weight=w)
    d, d_up = g.individual(y)[()], g.individual(y + 1.0)[()]
    assert 0.0 <= d <= 1.0
    assert (d_up <= d + 1e-12) if kind == "min" else (d_up >= d - 1e-12)
    assert g.extended(y)[()] >= d - 1e-12
