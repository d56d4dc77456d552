"""PPO surrogate objectives (to be maximised; means over the batch) and KL-PPO's beta rule."""

from __future__ import annotations

import chex
import jax.numpy as jnp


def _check_batch(name, arrays, names, scalars):
    # Trace-time checks (no runtime cost): per-sample terms pair up one to one (a [B] ratio
    # against [B, 1] advantages would silently broadcast to [B, B]); coefficients are scalars.
    chex.assert_equal_shape(
        list(arrays), custom_message=f"{name}: {', '.join(names)} must have the same shape"
    )
    chex.assert_type(list(arrays), float, custom_message=f"{name}: per-sample terms are floats")
    for label, value in scalars.items():
        chex.assert_rank(value, 0, custom_message=f"{name}: {label} must be a scalar")


def clip_objective(ratio, advantages, epsilon):
    """Clip-PPO surrogate (eq. 25-26): ``E[min(r A, clip(r, 1 - eps, 1 + eps) A)]``.

    ``ratio`` and ``advantages`` are per-sample arrays of one shape; ``epsilon`` a scalar.
    """
    _check_batch(
        "clip_objective", (ratio, advantages), ("ratio", "advantages"), {"epsilon": epsilon}
    )
    clipped = jnp.clip(ratio, 1.0 - epsilon, 1.0 + epsilon)
    return jnp.mean(jnp.minimum(ratio * advantages, clipped * advantages))


def kl_objective(ratio, advantages, kl, beta):
    """KL-PPO surrogate (eq. 24, Algorithm 1): ``E[r A - beta KL(pi_old(.|s) || pi_new(.|s))]``.

    ``ratio``, ``advantages`` and ``kl`` are per-sample arrays of one shape; ``beta`` a scalar.
    """
    _check_batch(
        "kl_objective", (ratio, advantages, kl), ("ratio", "advantages", "kl"), {"beta": beta}
    )
    return jnp.mean(ratio * advantages - beta * kl)


def cim_objective(ratio, advantages, cim_values, alpha):
    """CIM-PPO surrogate (Section IV.B, before Algorithm 2; CIM of eq. 36).

    ``E[r A - alpha CIM(pi_old(.|s), pi_new(.|s))]``, with ``alpha`` fixed (Table III: 1).
    ``ratio``, ``advantages`` and ``cim_values`` are per-sample arrays of one shape;
    ``alpha`` a scalar.
    """
    _check_batch(
        "cim_objective",
        (ratio, advantages, cim_values),
        ("ratio", "advantages", "cim_values"),
        {"alpha": alpha},
    )
    return jnp.mean(ratio * advantages - alpha * cim_values)


def adapt_kl_beta(beta, kl, d_targ, beta_min=1e-4, beta_max=10.0):
    """Algorithm 1's adaptive penalty coefficient.

    Halve beta if ``d < d_targ / 1.5``, double it if ``d > 1.5 d_targ``.

    ``d`` is the mean KL over the batch after the update. The result is clipped to
    ``[beta_min, beta_max]`` (the paper leaves beta unbounded; docs/PAPER.md, section 8).
    """
    beta = jnp.where(kl < d_targ / 1.5, beta / 2.0, beta)
    beta = jnp.where(kl > d_targ * 1.5, beta * 2.0, beta)
    return jnp.clip(beta, beta_min, beta_max)
