"""KL-PPO's surrogate (eq. 24) and Algorithm 1's adaptive beta as a registered penalty."""

from __future__ import annotations

import jax.numpy as jnp

from cimppo_jax.divergences.kl import gaussian_kl
from cimppo_jax.penalties.registry import Penalty, PolicyTerms, check_batch, register_penalty


def kl_objective(ratio, advantages, kl, beta):
    """KL-PPO surrogate (eq. 24, Algorithm 1): ``E[r A - beta KL(pi_old(.|s) || pi_new(.|s))]``.

    ``ratio``, ``advantages`` and ``kl`` are per-sample arrays of one shape; ``beta`` a scalar.
    """
    check_batch(
        "kl_objective", (ratio, advantages, kl), ("ratio", "advantages", "kl"), {"beta": beta}
    )
    return jnp.mean(ratio * advantages - beta * kl)


def adapt_kl_beta(beta, kl, d_targ, beta_min=1e-4, beta_max=10.0):
    """Algorithm 1's adaptive penalty coefficient.

    Halve beta if ``d < d_targ / 1.5``, double it if ``d > 1.5 d_targ``.

    ``d`` is the mean KL over the batch after the update. The result is clipped to
    ``[beta_min, beta_max]`` (the paper leaves beta unbounded; docs/PAPER.md, section 8).
    """
    beta = jnp.where(kl < d_targ / 1.5, beta / 2.0, beta)
    beta = jnp.where(kl > d_targ * 1.5, beta * 2.0, beta)
    return jnp.clip(beta, beta_min, beta_max)


def kl_surrogate(config, terms: PolicyTerms):
    """``E[r A - beta KL(pi_old || pi_new)]`` (eq. 24); ``beta`` is the carried coefficient."""
    return kl_objective(terms.ratio, terms.advantages, terms.kl, terms.coef)


def adapt_beta(config, beta, kl_after):
    """Algorithm 1: halve or double beta by the mean KL after the update, within bounds."""
    return adapt_kl_beta(beta, kl_after, config.d_targ, config.beta_min, config.beta_max)


def kl_after(config, mean_old, std_old, mean_new, std_new):
    """Algorithm 1's ``d``: ``KL(pi_old || pi_new)`` per state, between the policies before
    and after the update (its batch mean is what :func:`adapt_beta` reads)."""
    return gaussian_kl(mean_old, std_old, mean_new, std_new)


KL = register_penalty(
    Penalty(
        name="kl",
        objective=kl_surrogate,
        fields=("d_targ", "init_beta", "beta_min", "beta_max"),
        summary="KL-PPO: E[r A - beta KL(old || new)] with Algorithm 1's adaptive beta (eq. 24)",
        tuning=("d_targ", (0.003, 0.01, 0.03, 0.1, 0.3)),
        adapt=adapt_beta,
        adapt_statistic=kl_after,
        adapt_metric="kl_after_update",
    )
)
