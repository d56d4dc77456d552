"""PPO surrogate objectives (to be maximised; means over the batch) and KL-PPO's beta rule."""

from __future__ import annotations

import jax.numpy as jnp


def clip_objective(ratio, advantages, epsilon):
    """Clip-PPO surrogate (eq. 25-26): ``E[min(r A, clip(r, 1 - eps, 1 + eps) A)]``."""
    clipped = jnp.clip(ratio, 1.0 - epsilon, 1.0 + epsilon)
    return jnp.mean(jnp.minimum(ratio * advantages, clipped * advantages))


def kl_objective(ratio, advantages, kl, beta):
    """KL-PPO surrogate (eq. 24, Algorithm 1): ``E[r A - beta KL(pi_old(.|s) || pi_new(.|s))]``."""
    return jnp.mean(ratio * advantages - beta * kl)


def cim_objective(ratio, advantages, cim_values, alpha):
    """CIM-PPO surrogate (Section IV.C, before Algorithm 2).

    ``E[r A - alpha CIM(pi_old(.|s), pi_new(.|s))]``, with ``alpha`` fixed (Table III: 1).
    """
    return jnp.mean(ratio * advantages - alpha * cim_values)


def adapt_kl_beta(beta, kl, d_targ, beta_min=1e-4, beta_max=10.0):
    """Algorithm 1's adaptive penalty coefficient.

    Halve beta if ``d < d_targ / 1.5``, double it if ``d > 1.5 d_targ``.

    ``d`` is the mean KL over the batch after the update. The result is clipped to
    ``[beta_min, beta_max]`` (the paper leaves beta unbounded; NOTES.md section 6).
    """
    beta = jnp.where(kl < d_targ / 1.5, beta / 2.0, beta)
    beta = jnp.where(kl > d_targ * 1.5, beta * 2.0, beta)
    return jnp.clip(beta, beta_min, beta_max)
