"""Named CIM variants: the paper's form and the authors' CIM-1 / CIM-2 (docs/PAPER.md, s. 11)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax import CIM_VARIANTS, cim_variant, policy_cim, policy_loss, quadratic_cim
from cimppo_jax.penalties.cim import variant_of
from cimppo_jax.penalties.cim_taylor import taylor2_gaussian_cim


def policies(scale, key=0):
    k = jax.random.split(jax.random.PRNGKey(key), 3)
    mean_old = jax.random.normal(k[0], (64, 3))
    std_old = jnp.exp(0.3 * jax.random.normal(k[1], (64, 3)))
    d = scale * jax.random.normal(k[2], (64, 6))
    return mean_old, std_old, mean_old + d[:, :3], std_old + d[:, 3:], np.asarray(d, np.float64)


def test_variant_table():
    assert list(CIM_VARIANTS) == [
        "squared",
        "paper",
        "authors",
        "authors_gap",
        "authors2",
        "samples",
    ]
    squared = cim_variant("squared", kernel="biweight")  # the default form
    assert (squared.penalty, squared.kernel, squared.squared, squared.alpha) == (
        "cim",
        "biweight",
        True,
        1.0,
    )
    paper = cim_variant("paper", kernel="biweight")
    assert (paper.penalty, paper.kernel, paper.squared, paper.alpha, paper.sigma) == (
        "cim",
        "biweight",
        False,
        1.0,
        1.0,
    )
    authors = cim_variant("authors", kernel="biweight")  # the authors' kernel is fixed
    assert (authors.penalty, authors.alpha) == ("cim_quadratic", 5.0)  # the literal CIM-1
    gap = cim_variant("authors_gap", kernel="biweight")
    assert (gap.penalty, gap.kernel, gap.squared, gap.alpha, gap.estimator) == (
        "cim",
        "gaussian",
        True,
        5.0,
        "params",
    )
    # The literal form's logged `cim` diagnostic is its bounded counterpart's penalty.
    assert (authors.kernel, authors.squared, authors.estimator) == ("gaussian", True, "params")
    assert cim_variant("samples").estimator == "samples"
    assert cim_variant("authors", alpha=0.3).alpha == 0.3  # explicit flags override
    for name in CIM_VARIANTS:
        assert variant_of(cim_variant(name, kernel="triangular")) == name
    assert variant_of(cim_variant("authors", alpha=1.0)) is None
    with pytest.raises(ValueError, match=r"invalid cim variant 'author'; valid choices are"):
        cim_variant("author")


def test_authors_gap_is_mean_half_squared_difference_for_small_d():
    """CIM-1 = mean(D^2 / 2) over the 2d entries: the squared gaussian CIM to first order."""
    m0, s0, m1, s1, d = policies(1e-3)
    c = cim_variant("authors_gap")
    got = policy_cim(
        m0, s0, m1, s1, c.kernel, c.sigma, estimator=c.estimator, num_samples=1, squared=c.squared
    )
    np.testing.assert_allclose(got, np.mean(d**2 / 2, axis=-1), rtol=1e-4)


def authors_learn_cim(mu, sigma, mu_old, sigma_old, ratio, advantage, alpha=5.0, gap=False):
    """The authors' ``learn_cim`` (CIM-1, continuous actions) transcribed to NumPy, float64;
    ``gap=True``: the same with the gaussian gap ``-expm1(-D^2 / 2)`` for ``D^2 / 2``."""
    theta = np.concatenate((mu, sigma), axis=1)
    theta_old = np.concatenate((mu_old, sigma_old), axis=1)
    delta_pi = theta - theta_old
    cim = -np.expm1(-(delta_pi**2) / 2) if gap else delta_pi**2 / 2  # first-order expand
    loss1 = np.mean(ratio * advantage)
    loss2 = np.mean(cim)
    return -(loss1 - alpha * loss2), loss2


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("name", ["authors", "authors_gap"])
def test_authors_forms_match_a_numpy_transcription_of_their_code(name, seed):
    """Both forms on random batches, to 1e-6 relative: the loss and the penalty."""
    rng = np.random.default_rng(seed)
    b, dims = int(rng.integers(2, 65)), int(rng.integers(1, 7))
    mean_old = rng.normal(size=(b, dims))
    std_old = np.exp(0.3 * rng.normal(size=(b, dims)))
    mean_new = mean_old + rng.uniform(0.01, 2.0) * rng.normal(size=(b, dims))
    std_new = std_old + 0.3 * rng.normal(size=(b, dims))
    log_new, log_old = 0.1 * rng.normal(size=b), 0.1 * rng.normal(size=b)
    adv = rng.normal(size=b) + 3.0  # no cancellation between the two terms
    f32 = [np.float32(x) for x in (mean_old, std_old, mean_new, std_new, log_new, log_old, adv)]
    m0, s0, m1, s1, ln, lo, a = (x.astype(np.float64) for x in f32)
    want, want_penalty = authors_learn_cim(
        m1, s1, m0, s0, np.exp(ln - lo), a, gap=name == "authors_gap"
    )
    config = cim_variant(name)
    loss, diag = policy_loss(config, f32[4], f32[5], f32[6], *f32[:4])
    np.testing.assert_allclose(float(loss), want, rtol=1e-6)
    if name == "authors":
        got_penalty = jnp.mean(quadratic_cim(*f32[:4]))
    else:
        got_penalty = diag["cim"]  # the penalised CIM^2 itself
    np.testing.assert_allclose(float(got_penalty), want_penalty, rtol=1e-6)


def test_the_gap_equals_the_quadratic_to_first_order_and_falls_below_it_at_d_1_2():
    """The issue's numbers: gap / quadratic ~ 1 for small steps, well below 1 at D ~ 1-2;
    the gap's slope peaks at D = 1 and is 0.017 at D = 3 where the quadratic's is 1.5."""

    def both(m0, s0, m1, s1):
        g = policy_cim(m0, s0, m1, s1, "gaussian", 1.0, squared=True)
        return jnp.mean(g), jnp.mean(quadratic_cim(m0, s0, m1, s1))

    ratios = []
    for scale in (0.01, 0.1, 0.5, 1.0, 2.0):
        m0, s0, m1, s1, d = policies(scale)
        g, q = both(m0, s0, m1, s1)
        ratios.append(float(g / q))
        # First order: the gap's next Taylor term is -(D^2 / 2)^2 / 2.
        second = np.mean(d**2 / 2 - (d**2 / 2) ** 2 / 2) / np.mean(d**2 / 2)
        if scale <= 0.1:  # the next term, +(D^2 / 2)^3 / 6, is ~1e-4 of it at 0.1
            np.testing.assert_allclose(ratios[-1], second, rtol=1e-6 if scale < 0.1 else 1e-4)
    assert abs(ratios[0] - 1) < 1e-4 and ratios[1] > 0.99
    assert ratios == sorted(ratios, reverse=True)
    assert ratios[3] < 0.7 and ratios[4] < 0.35  # E over D ~ N(0, s^2): 0.59 and 0.28
    # One state, d = 1, the mean moved by D: slopes of the mean over the 2 entries.
    z, o = jnp.zeros((1, 1)), jnp.ones((1, 1))

    def slopes(step):
        at = jnp.full((1, 1), step)
        g, q = (jax.grad(lambda m, i=i: both(z, o, m, o)[i])(at)[0, 0] for i in (0, 1))
        return float(g), float(q)

    np.testing.assert_allclose(slopes(1.0), (np.exp(-0.5) / 2, 0.5), rtol=1e-6)
    np.testing.assert_allclose(slopes(3.0), (1.5 * np.exp(-4.5), 1.5), rtol=1e-5)
    assert round(slopes(3.0)[0], 3) == 0.017
    gap_slopes = [slopes(x)[0] for x in (0.5, 0.9, 1.0, 1.1, 2.0)]
    assert max(gap_slopes) == gap_slopes[2]  # the gap's slope peaks at D = 1


def test_authors_cim2_formula_and_loss():
    m0, s0, m1, s1, d = policies(0.5)
    x = d**2 / 2
    want = np.mean(x - x**2 / 2, axis=-1) / math.sqrt(2 * math.pi)
    np.testing.assert_allclose(taylor2_gaussian_cim(m0, s0, m1, s1), want, rtol=1e-5)
    config = cim_variant("authors2")
    adv = jnp.linspace(-1.0, 1.0, 64)
    loss, _ = policy_loss(config, jnp.zeros(64), jnp.zeros(64), adv, m0, s0, m1, s1)
    np.testing.assert_allclose(loss, -(np.mean(adv) - 5.0 * np.mean(want)), rtol=1e-5)
    # Not a metric: large differences make it negative (it rewards moving far away).
    m0, s0, m1, s1, _ = policies(5.0)
    assert float(jnp.mean(taylor2_gaussian_cim(m0, s0, m1, s1))) < 0
