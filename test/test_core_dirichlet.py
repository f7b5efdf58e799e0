"""Dirichlet over temperatures: seeded sampling, Minka's fit and the concentration checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import digamma

from hipbi_ros.core import dirichlet
from hipbi_ros.core.exceptions import ConcentrationError, ShapeError, SimplexError
from hipbi_ros.core.planners.distributions import DirichletSchedule

ALPHA = np.array([2.0, 5.0, 0.5, 10.0])


@pytest.fixture(scope="module")
def draws():
    return dirichlet.sample(ALPHA, 20000, np.random.default_rng(1234))


def test_fit_recovers_known_alpha_from_cold_start(draws):
    r = dirichlet.fit(draws)
    np.testing.assert_allclose(r.alpha, ALPHA, rtol=0.05)
    np.testing.assert_allclose(r.mean, ALPHA / ALPHA.sum(), rtol=0.05)
    assert r.precision == pytest.approx(ALPHA.sum(), rel=0.05)
    np.testing.assert_allclose(r.alpha, r.precision * r.mean, rtol=1e-12)
    assert r.iterations < 50  # converged, not stopped by max_iter


@pytest.mark.parametrize(
    "init", [np.ones(4), np.array([30.0, 1.0, 1.0, 1.0]), np.full(4, 0.1), 50 * ALPHA],
    ids=["uniform", "skewed", "tiny", "too-precise"],
)
def test_fit_recovers_known_alpha_from_warm_start(draws, init):
    r = dirichlet.fit(draws, init)
    np.testing.assert_allclose(r.alpha, ALPHA, rtol=0.05)
    assert r.iterations < 50
    # Warm and cold starts find the same maximum.
    np.testing.assert_allclose(r.alpha, dirichlet.fit(draws).alpha, rtol=1e-4)


def test_fit_with_weights_equals_fit_with_repeated_samples():
    rng = np.random.default_rng(5)
    x = dirichlet.sample(ALPHA, 30, rng)
    w = rng.integers(1, 4, 30)
    a = dirichlet.fit(x, weights=w.astype(float)).alpha
    b = dirichlet.fit(np.repeat(x, w, axis=0)).alpha
    np.testing.assert_allclose(a, b, rtol=1e-6)


def test_samples_are_on_the_simplex_and_strictly_positive():
    rng = np.random.default_rng(0)
    for alpha in (ALPHA, np.full(5, 1e-3), np.array([1e-4, 1e3, 1.0])):
        x = dirichlet.sample(alpha, 2000, rng)
        assert x.shape == (2000, alpha.shape[0])
        assert np.all(x > 0)
        np.testing.assert_allclose(x.sum(axis=1), 1.0, atol=1e-12)
        dirichlet.check_simplex(x)


def test_samples_are_reproducible_for_a_seed():
    a = dirichlet.sample(ALPHA, 100, np.random.default_rng(7))
    b = dirichlet.sample(ALPHA, 100, np.random.default_rng(7))
    c = dirichlet.sample(ALPHA, 100, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_sample_mean_matches_alpha():
    x = dirichlet.sample(ALPHA, 20000, np.random.default_rng(3))
    np.testing.assert_allclose(x.mean(axis=0), dirichlet.mean(ALPHA), atol=5e-3)


@pytest.mark.parametrize("init", [None, np.ones(4)], ids=["cold", "warm"])
def test_fit_is_robust_to_tiny_and_zero_components(init):
    rng = np.random.default_rng(9)
    p = rng.dirichlet(np.ones(4), 12)
    p[:, 0] = 1e-300
    p[:4, 1] = 0.0
    p[4:6, 3] = 5e-324  # the smallest subnormal
    p = p / p.sum(axis=1, keepdims=True)
    assert np.any(p == 0.0)
    # Any log(0), 0/0, overflow or underflow inside the fit raises here.
    with np.errstate(all="raise"):
        r = dirichlet.fit(p, init)
    assert np.all(np.isfinite(r.alpha)) and np.all(r.alpha > 0)
    np.testing.assert_allclose(r.mean.sum(), 1.0, rtol=1e-12)
    # The component that is ~0 in every elite gets the smallest concentration.
    assert np.argmin(r.alpha) == 0


@pytest.mark.parametrize("init", [None, np.ones(4)], ids=["cold", "warm"])
@pytest.mark.parametrize("s_max", [200.0, 1e4])
def test_identical_elites_do_not_diverge(init, s_max):
    m = np.array([0.1, 0.2, 0.3, 0.4])
    with np.errstate(all="raise"):
        r = dirichlet.fit(np.tile(m, (8, 1)), init, s_max=s_max)
    assert r.precision == s_max
    assert np.all(np.isfinite(r.alpha))
    np.testing.assert_allclose(r.mean, m, atol=2e-3)


@pytest.mark.parametrize("s_min", [1.0, 2.0, 8.0])
def test_precision_floor_is_respected(s_min):
    # Very spread elites: the maximum-likelihood precision (~0.2) is below any floor.
    x = dirichlet.sample(np.full(4, 0.05), 200, np.random.default_rng(4))
    r = dirichlet.fit(x, s_min=s_min)
    assert r.precision == s_min
    np.testing.assert_allclose(r.alpha.sum(), s_min, rtol=1e-12)
    # Not a clip of a precision that would be higher anyway.
    x = dirichlet.sample(ALPHA, 2000, np.random.default_rng(4))
    assert dirichlet.fit(x, s_min=s_min).precision > 15.0


@pytest.mark.parametrize(
    "alpha,shown",
    [([1.0, 0.0, 2.0], r"\[1\.0, 0\.0, 2\.0\]"), ([1.0, -2.0], r"\[1\.0, -2\.0\]"),
     ([1.0, np.nan], r"\[1\.0, nan\]"), ([np.inf, 1.0], r"\[inf, 1\.0\]")],
    ids=["zero", "negative", "nan", "inf"],
)
def test_non_positive_or_non_finite_concentration_raises_naming_alpha(alpha, shown):
    msg = r"^alpha: Dirichlet concentrations must be finite and > 0, got " + shown
    with pytest.raises(ConcentrationError, match=msg):
        dirichlet.sample(alpha, 3, np.random.default_rng(0))
    with pytest.raises(ConcentrationError, match=msg):
        dirichlet.mean(alpha)
    with pytest.raises(ConcentrationError, match=msg):
        dirichlet.check_concentration(alpha)
    x = np.full((3, len(alpha)), 1.0 / len(alpha))
    with pytest.raises(ConcentrationError, match=r"^init_alpha: Dirichlet concentrations"):
        dirichlet.fit(x, alpha)
    with pytest.raises(ConcentrationError, match=r"^alpha0: Dirichlet concentrations"):
        DirichletSchedule(alpha)


def test_concentration_of_wrong_shape_raises_naming_alpha():
    with pytest.raises(ShapeError, match=r"^alpha: expected shape \(E,\) with E >= 2, got \(1,\)"):
        dirichlet.sample([1.0], 3, np.random.default_rng(0))
    with pytest.raises(ShapeError, match=r"^alpha: expected shape \(E,\).*got \(2, 2\)"):
        dirichlet.mean(np.ones((2, 2)))
    with pytest.raises(ShapeError, match=r"^init_alpha: expected shape \(3,\), got \(4,\)"):
        dirichlet.fit(np.full((2, 3), 1 / 3), np.ones(4))


def test_bad_precision_bounds_raise():
    x = np.full((2, 3), 1 / 3)
    with pytest.raises(ConcentrationError, match=r"^s_min, s_max: expected 0 < s_min <= s_max"):
        dirichlet.fit(x, s_min=5.0, s_max=1.0)
    with pytest.raises(ConcentrationError, match=r"^s_min, s_max"):
        dirichlet.fit(x, s_min=0.0)


@pytest.mark.parametrize(
    "rows,match",
    [
        ([[0.5, 0.6, 0.1]], r"^samples: expected non-negative weights that sum to 1, got min "),
        ([[1.2, -0.2, 0.0]], r"^samples: expected non-negative weights.*min -0\.2"),
        ([[0.5, np.nan, 0.5]], r"^samples: expected finite weights, got NaN/inf"),
    ],
    ids=["sum", "negative", "nan"],
)
def test_samples_off_the_simplex_raise(rows, match):
    with pytest.raises(SimplexError, match=match):
        dirichlet.fit(np.array(rows))


def test_check_simplex_names_its_argument():
    with pytest.raises(SimplexError, match=r"^beta: expected non-negative weights"):
        dirichlet.check_simplex([[0.2, 0.2]])
    with pytest.raises(SimplexError, match=r"^schedule: "):
        dirichlet.check_simplex([0.2, 0.2], name="schedule")
    dirichlet.check_simplex([0.25, 0.75])


def test_fit_rejects_bad_sample_shape_and_weights():
    with pytest.raises(ShapeError, match=r"^samples: expected shape \(N, E\)"):
        dirichlet.fit(np.array([0.5, 0.5]))
    with pytest.raises(ShapeError, match=r"^weights: expected \(2,\) non-negative"):
        dirichlet.fit(np.full((2, 2), 0.5), weights=[1.0, -1.0])


def test_inv_digamma_inverts_scipy_digamma():
    x = np.logspace(-3, 4, 57)
    x = x[np.abs(x - 1.0) > 1e-3]  # x == 1 is covered separately below
    np.testing.assert_allclose(dirichlet.inv_digamma(digamma(x)), x, rtol=1e-10)
    y = np.linspace(-50.0, 8.0, 59)
    np.testing.assert_allclose(digamma(dirichlet.inv_digamma(y)), y, rtol=1e-10, atol=1e-10)


def test_inv_digamma_raises_no_floating_point_error_at_digamma_of_one():
    with np.errstate(all="raise"):
        x = dirichlet.inv_digamma(digamma(np.array([1.0, 2.0])))
    np.testing.assert_allclose(x, [1.0, 2.0], rtol=1e-10)


def test_dirichlet_schedule_fit_stays_positive_and_warm_start_caps_precision():
    rng = np.random.default_rng(6)
    d = DirichletSchedule(np.ones(3), segments=2, s_min=2.0, s_max=500.0, warm_precision=8.0,
                          prior_mix=0.5)
    x = d.sample(16, rng)
    assert x.shape == (16, 2, 3)
    d.fit(np.tile(x[:1], (8, 1, 1)), momentum=0.1)  # identical elites -> precision at s_max
    assert np.all(d.alpha > 0) and np.all(np.isfinite(d.alpha))
    assert np.all(d.alpha.sum(axis=1) > 100.0)
    d.warm_start()
    np.testing.assert_allclose(d.alpha.sum(axis=1), 0.5 * 8.0 + 0.5 * 3.0, rtol=1e-12)


def test_trigamma_is_polygamma_one_to_the_bit():
    from scipy.special import polygamma

    from hipbi_ros.core.dirichlet import trigamma

    x = np.random.default_rng(0).uniform(1e-6, 300.0, 2000)
    np.testing.assert_array_equal(trigamma(x), polygamma(1, x))
    assert trigamma(2.5) == polygamma(1, 2.5)
