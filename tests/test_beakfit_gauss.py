"""The robust Gaussian fitter: Table 1 recovery, canonical order, degenerate rejection, statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from beakfit import gauss
from beakfit.formats import TABLE1

X = np.linspace(0, 1, 100)


@pytest.mark.parametrize("name", sorted(TABLE1))
def test_exact_table1_curves_are_recovered_to_1e4(name):
    p = np.array(TABLE1[name])
    fit = gauss.fit_gauss(X, gauss.model(X, p), 2)
    assert fit.converged
    np.testing.assert_allclose(fit.params, p, atol=1e-4)
    assert fit.r2 == pytest.approx(1.0, abs=1e-12)


def test_canonical_order_puts_base_side_term_first_and_takes_abs_width():
    p = np.array([0.3, 0.29, -0.18, 0.98, 0.9, 0.41])
    np.testing.assert_array_equal(gauss.canonical(p), [0.98, 0.9, 0.41, 0.3, 0.29, 0.18])


def test_statistics_follow_matlab_definitions():
    p = np.array(TABLE1["S3"])
    rng = np.random.default_rng(3)
    y = gauss.model(X, p) + rng.normal(0, 0.02, X.size)
    fit = gauss.fit_gauss(X, y, 2)
    r = y - fit(X)
    sse = float(r @ r)
    assert fit.sse == pytest.approx(sse)
    assert fit.rmse == pytest.approx(math.sqrt(sse / (100 - 6)))
    assert fit.rmse_n == pytest.approx(math.sqrt(sse / 100))
    assert fit.r2 == pytest.approx(1 - sse / np.sum((y - y.mean()) ** 2))
    assert fit.dfe == 94
    j = gauss.jacobian(X, fit.params)
    se = np.sqrt(np.diag(sse / 94 * np.linalg.inv(j.T @ j)))
    np.testing.assert_allclose(fit.stderr, se, rtol=1e-6)
    assert fit.bic == pytest.approx(100 * math.log(sse / 100) + 7 * math.log(100))
    assert fit.aic == pytest.approx(100 * math.log(sse / 100) + 14)


def test_jacobian_matches_finite_differences():
    p = np.array(TABLE1["S1"])
    j = gauss.jacobian(X, p)
    h = 1e-7
    for k in range(6):
        dp = np.zeros(6)
        dp[k] = h
        fd = (gauss.model(X, p + dp) - gauss.model(X, p - dp)) / (2 * h)
        np.testing.assert_allclose(j[:, k], fd, atol=1e-6)


@pytest.mark.parametrize("p, reason", [
    ([0.98, 0.9, 0.41, 0.3, 0.29, 0.02], "spike"),
    ([0.98, 0.9, 0.41, 0.3, 0.905, 0.40], "duplicate"),
    ([0.98, 0.9, 0.41, 1e-6, 0.29, 0.18], "vanishing"),
    ([0.98, 0.9, 0.41, 0.3, -0.3, 0.18], "outside"),
])
def test_degenerate_solutions_are_rejected(p, reason):
    box = gauss._box(X, gauss.model(X, np.array(TABLE1["S1"])), 2, 0.02)
    assert reason in gauss.admissible(gauss.canonical(np.array(p)), box, 1.0)


def test_good_solution_is_admissible():
    box = gauss._box(X, X, 2, 0.02)
    assert gauss.admissible(np.array(TABLE1["S2"]), box, 1.0) == ""


def test_fit_fails_loudly_without_an_admissible_solution():
    res = gauss.fit_gauss(X, np.zeros_like(X), 2)
    assert not res and "no admissible 2-term fit" in res.message
    res = gauss.fit_gauss(X[:6], X[:6], 2)
    assert not res and "cannot determine" in res.message


def test_term_selection_needs_no_more_terms_than_the_data():
    y1 = 0.9 * np.exp(-(((X - 0.8) / 0.3) ** 2)) + np.random.default_rng(0).normal(0, 0.01, X.size)
    assert gauss.select_terms(X, y1, 3).best.n_terms == 1
    y2 = gauss.model(X, np.array(TABLE1["S4"])) + np.random.default_rng(1).normal(0, 0.01, X.size)
    sel = gauss.select_terms(X, y2, 4)
    assert sel.best.n_terms == 2 and set(sel.table) == {1, 2, 3, 4}


params2 = st.tuples(
    st.floats(0.8, 1.1), st.floats(0.75, 1.1), st.floats(0.3, 0.5),
    st.floats(0.2, 0.5), st.floats(0.2, 0.45), st.floats(0.1, 0.2),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(p=params2)
def test_property_noise_free_random_valid_parameters_are_recovered(p):
    p = np.array(p)
    fit = gauss.fit_gauss(X, gauss.model(X, p), 2)
    assert fit.converged
    assert gauss.max_curve_diff(fit.params, p) < 1e-6
    np.testing.assert_allclose(fit.params, p, atol=1e-3)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(p=params2, seed=st.integers(0, 2**16))
def test_property_noisy_fit_is_canonical_admissible_and_no_worse_than_truth(p, seed):
    p = np.array(p)
    y = gauss.model(X, p) + np.random.default_rng(seed).normal(0, 0.01, X.size)
    fit = gauss.fit_gauss(X, y, 2, rng=seed)
    assert fit.converged
    q = fit.params.reshape(-1, 3)
    assert q[0, 1] >= q[1, 1] and np.all(q[:, 0] >= 0) and np.all(q[:, 2] > 0.02)
    # the truth is one candidate, so a global search must reach at least its SSE
    assert fit.sse <= float(np.sum((gauss.model(X, p) - y) ** 2)) * (1 + 1e-9)
    assert 0 < fit.rmse_n < fit.rmse


def test_stderr_matches_the_scatter_over_noise_replicates():
    p = np.array(TABLE1["S2"])
    y0 = gauss.model(X, p)
    rng = np.random.default_rng(7)
    fits = [gauss.fit_gauss(X, y0 + rng.normal(0, 0.02, X.size), 2, n_random=0) for _ in range(80)]
    scatter = np.std([f.params for f in fits], axis=0, ddof=1)
    reported = np.median([f.stderr for f in fits], axis=0)
    np.testing.assert_allclose(reported / scatter, 1.0, atol=0.35)
