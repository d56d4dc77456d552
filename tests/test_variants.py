"""Named CIM variants: the paper's form and the authors' CIM-1 / CIM-2 (docs/PAPER.md, s. 11)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax import CIM_VARIANTS, cim_variant, policy_cim, policy_loss
from cimppo_jax.penalties.cim import variant_of
from cimppo_jax.penalties.cim_taylor import taylor2_gaussian_cim


def policies(scale, key=0):
    k = jax.random.split(jax.random.PRNGKey(key), 3)
    mean_old = jax.random.normal(k[0], (64, 3))
    std_old = jnp.exp(0.3 * jax.random.normal(k[1], (64, 3)))
    d = scale * jax.random.normal(k[2], (64, 6))
    return mean_old, std_old, mean_old + d[:, :3], std_old + d[:, 3:], np.asarray(d, np.float64)


def test_variant_table():
    assert list(CIM_VARIANTS) == ["paper", "authors", "authors2", "samples"]
    paper = cim_variant("paper", kernel="biweight")
    assert (paper.penalty, paper.kernel, paper.squared, paper.alpha, paper.sigma) == (
        "cim",
        "biweight",
        False,
        1.0,
        1.0,
    )
    authors = cim_variant("authors", kernel="biweight")  # the authors' kernel is fixed
    assert (authors.kernel, authors.squared, authors.alpha, authors.estimator) == (
        "gaussian",
        True,
        5.0,
        "params",
    )
    assert cim_variant("samples").estimator == "samples"
    assert cim_variant("authors", alpha=0.3).alpha == 0.3  # explicit flags override
    for name in CIM_VARIANTS:
        assert variant_of(cim_variant(name, kernel="triangular")) == name
    assert variant_of(cim_variant("authors", alpha=1.0)) is None
    with pytest.raises(ValueError, match=r"invalid cim variant 'author'; valid choices are"):
        cim_variant("author")


def test_authors_cim1_is_mean_half_squared_difference_for_small_d():
    """CIM-1 = mean(D^2 / 2) over the 2d entries: the squared gaussian CIM to first order."""
    m0, s0, m1, s1, d = policies(1e-3)
    c = cim_variant("authors")
    got = policy_cim(m0, s0, m1, s1, c.kernel, c.sigma, c.estimator, None, 1, c.squared)
    np.testing.assert_allclose(got, np.mean(d**2 / 2, axis=-1), rtol=1e-4)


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
