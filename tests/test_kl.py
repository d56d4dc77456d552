"""KL of diagonal Gaussians, its asymmetry and Theorem 1's term (Section III.D, Appendix A)."""

import functools

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax import gaussian_kl as _gaussian_kl
from cimppo_jax import kl_asymmetry as _kl_asymmetry
from cimppo_jax import theorem1_term as _theorem1_term

# Jitted: one small compilation per shape instead of one per primitive run eagerly, with
# XLA's CPU backend optimisation (which dominates compile time at these sizes) turned down.
fast_jit = functools.partial(jax.jit, compiler_options={"xla_backend_optimization_level": 0})
gaussian_kl = fast_jit(_gaussian_kl)
kl_asymmetry = fast_jit(_kl_asymmetry)
theorem1_term = fast_jit(_theorem1_term)


def _gaussians(seed, shape=(4, 3)):
    rng = np.random.default_rng(seed)
    m1 = rng.normal(size=shape)
    s1 = np.exp(0.4 * rng.normal(size=shape))
    m2 = m1 + 0.5 * rng.normal(size=shape)
    s2 = s1 * np.exp(0.3 * rng.normal(size=shape))
    return tuple(jnp.asarray(v, jnp.float32) for v in (m1, s1, m2, s2))


def _kl_1d(m1, s1, m2, s2):
    """docs/PAPER.md, section 8, 1-D: log(s2/s1) + (s1^2 + (m1-m2)^2) / (2 s2^2) - 1/2."""
    return np.log(s2 / s1) + (s1**2 + (m1 - m2) ** 2) / (2 * s2**2) - 0.5


def test_gaussian_kl_matches_distrax():
    m1, s1, m2, s2 = _gaussians(0)
    got = gaussian_kl(m1, s1, m2, s2)
    ref = distrax.MultivariateNormalDiag(m1, s1).kl_divergence(
        distrax.MultivariateNormalDiag(m2, s2)
    )
    assert got.shape == (4,)
    np.testing.assert_allclose(np.asarray(got), np.asarray(ref), rtol=1e-5, atol=1e-6)


def test_gaussian_kl_matches_monte_carlo():
    m1, s1 = jnp.asarray([0.3, -1.0]), jnp.asarray([0.8, 1.2])
    m2, s2 = jnp.asarray([0.6, -0.5]), jnp.asarray([1.0, 0.9])

    @fast_jit
    def monte_carlo(key):
        p, q = distrax.MultivariateNormalDiag(m1, s1), distrax.MultivariateNormalDiag(m2, s2)
        x = p.sample(seed=key, sample_shape=(100_000,))
        return jnp.mean(p.log_prob(x) - q.log_prob(x))

    mc = float(monte_carlo(jax.random.PRNGKey(0)))
    exact = float(gaussian_kl(m1, s1, m2, s2))
    assert exact > 0.1
    assert mc == pytest.approx(exact, abs=0.02)


def test_gaussian_kl_basic_properties():
    m1, s1, m2, s2 = _gaussians(1)
    np.testing.assert_allclose(np.asarray(gaussian_kl(m1, s1, m1, s1)), 0.0, atol=1e-6)
    assert np.all(np.asarray(gaussian_kl(m1, s1, m2, s2)) > 0.0)
    # Sum over the last axis of 1-D KLs (diagonal covariance).
    per_dim = _kl_1d(*(np.asarray(v, np.float64) for v in (m1, s1, m2, s2)))
    np.testing.assert_allclose(
        np.asarray(gaussian_kl(m1, s1, m2, s2)), per_dim.sum(-1), rtol=1e-5, atol=1e-6
    )


def test_appendix_multivariate_kl_as_printed_is_wrong():
    """Appendix A's last line has log(|S1|/|S2|) and tr(S1^-1 S2): not the KL.

    docs/PAPER.md, section 8.
    """
    m1, s1, m2, s2 = (np.asarray(v, np.float64)[0] for v in _gaussians(2))
    v1, v2 = s1**2, s2**2
    n = m1.size
    printed = 0.5 * np.log(np.prod(v1) / np.prod(v2)) + 0.5 * np.sum(v2 / v1 + (m2 - m1) ** 2 / v2)
    printed -= n / 2
    correct = 0.5 * (
        np.log(np.prod(v2) / np.prod(v1)) + np.sum(v1 / v2) + np.sum((m2 - m1) ** 2 / v2) - n
    )
    got = float(gaussian_kl(*(jnp.asarray(v, jnp.float32) for v in (m1, s1, m2, s2))))
    assert got == pytest.approx(correct, rel=1e-5)
    assert abs(printed - correct) > 1e-2


def test_kl_asymmetry_is_difference_of_two_kls():
    m1, s1, m2, s2 = _gaussians(3)
    got = kl_asymmetry(m1, s1, m2, s2)
    ref = gaussian_kl(m1, s1, m2, s2) - gaussian_kl(m2, s2, m1, s1)
    assert got.shape == (4,)
    np.testing.assert_allclose(np.asarray(got), np.asarray(ref), rtol=1e-4, atol=1e-5)
    # Antisymmetric, zero for identical distributions.
    np.testing.assert_allclose(
        np.asarray(kl_asymmetry(m2, s2, m1, s1)), -np.asarray(got), rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(np.asarray(kl_asymmetry(m1, s1, m1, s1)), 0.0, atol=1e-6)


def test_kl_asymmetry_closed_form_1d():
    """Appendix A's final form (docs/PAPER.md, section 8) against the 1-D formula, float64."""
    rng = np.random.default_rng(0)
    m1, m2 = rng.normal(size=50), rng.normal(size=50)
    s1, s2 = np.exp(rng.normal(size=50) * 0.5), np.exp(rng.normal(size=50) * 0.5)
    closed = np.log((s2 / s1) ** 2) + (s1**2 - s2**2) * ((m1 - m2) ** 2 + s1**2 + s2**2) / (
        2 * s1**2 * s2**2
    )
    np.testing.assert_allclose(closed, _kl_1d(m1, s1, m2, s2) - _kl_1d(m2, s2, m1, s1), rtol=1e-10)
    got = kl_asymmetry(*(jnp.asarray(v[:, None], jnp.float32) for v in (m1, s1, m2, s2)))
    np.testing.assert_allclose(np.asarray(got), closed, rtol=1e-4, atol=1e-5)
    # The copy printed in Section III.D drops the factor (s1^2 - s2^2): it is not the asymmetry.
    printed_iiid = np.log((s2 / s1) ** 2) + ((m2 - m1) ** 2 + s1**2 + s2**2) / (2 * s1**2 * s2**2)
    assert np.max(np.abs(printed_iiid - closed)) > 0.1
    # ... and is not even zero for identical distributions (it gives 1 / s^2 there).
    same = np.log((s1 / s1) ** 2) + (0.0 + 2 * s1**2) / (2 * s1**4)
    np.testing.assert_allclose(same, 1.0 / s1**2, rtol=1e-12)


def test_theorem1_term_is_minus_equal_mean_asymmetry():
    """Theorem 1's printed sum_i log(h_i^2 exp((1 - h_i^4) / (2 h_i^2))), h = s1 / s2.

    With equal means, KL(pi1||pi2) - KL(pi2||pi1) = sum_i [(h_i^4 - 1)/(2 h_i^2) - 2 log h_i],
    the negative of the printed term (docs/PAPER.md, section 8).
    """
    m, s1, _, s2 = _gaussians(4)
    term = np.asarray(theorem1_term(s1, s2))
    assert term.shape == (4,)
    h = np.asarray(s1, np.float64) / np.asarray(s2, np.float64)
    printed = np.sum(np.log(h**2 * np.exp((1 - h**4) / (2 * h**2))), axis=-1)
    np.testing.assert_allclose(term, printed, rtol=1e-4, atol=1e-5)
    true_asym = np.sum((h**4 - 1) / (2 * h**2) - 2 * np.log(h), axis=-1)
    np.testing.assert_allclose(
        np.asarray(kl_asymmetry(m, s1, m, s2)), true_asym, rtol=1e-4, atol=1e-5
    )
    # The relation: theorem1_term(s1, s2) = -(KL(pi1||pi2) - KL(pi2||pi1)) = KL(pi2||pi1) - ...
    np.testing.assert_allclose(term, -np.asarray(kl_asymmetry(m, s1, m, s2)), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(term, np.asarray(kl_asymmetry(m, s2, m, s1)), rtol=1e-4, atol=1e-5)
    # It does not hold once the means differ.
    assert not np.allclose(term, np.asarray(kl_asymmetry(m, s1, m + 1.0, s2)), atol=1e-2)


def test_theorem1_term_sign():
    """Zero at h = 1, positive for h < 1, negative for h > 1 (it decreases in h^2)."""
    h = jnp.asarray([[0.25], [0.5], [0.9], [1.0], [1.1], [2.0], [4.0]])
    term = np.asarray(theorem1_term(h, jnp.ones_like(h)))
    assert term[3] == pytest.approx(0.0, abs=1e-7)
    assert np.all(term[:3] > 0) and np.all(term[4:] < 0)
    assert np.all(np.diff(term) < 0)
    # Summed over dimensions: n equal ratios give n times the 1-D term.
    h3 = jnp.full((1, 3), 0.5)
    assert float(theorem1_term(h3, jnp.ones_like(h3))[0]) == pytest.approx(3 * term[1], rel=1e-5)


def test_kl_functions_reject_mismatched_shapes():
    m1, s1, m2, s2 = _gaussians(5)
    with pytest.raises(AssertionError, match="one shape"):
        _gaussian_kl(m1, s1, m2[:, :2], s2[:, :2])
    with pytest.raises(AssertionError, match="one shape"):
        _gaussian_kl(m1, s1[0], m2, s2)  # a [d] std would broadcast silently
    with pytest.raises(AssertionError, match="one shape"):
        _kl_asymmetry(m1, s1, m2, s2[:2])
    with pytest.raises(AssertionError, match="one shape"):
        theorem1_term(s1, s2[:, :1])  # checked while tracing, inside jit
    with pytest.raises(AssertionError, match="d >= 1"):
        _gaussian_kl(*(jnp.ones(()) for _ in range(4)))
