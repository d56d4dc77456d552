"""Clip-PPO's surrogate (eq. 25-26) as a registered penalty."""

from __future__ import annotations

import jax.numpy as jnp

from cimppo_jax.penalties.registry import Penalty, PolicyTerms, check_batch, register_penalty


def clip_objective(ratio, advantages, epsilon):
    """Clip-PPO surrogate (eq. 25-26): ``E[min(r A, clip(r, 1 - eps, 1 + eps) A)]``.

    ``ratio`` and ``advantages`` are per-sample arrays of one shape; ``epsilon`` a scalar.
    """
    check_batch(
        "clip_objective", (ratio, advantages), ("ratio", "advantages"), {"epsilon": epsilon}
    )
    clipped = jnp.clip(ratio, 1.0 - epsilon, 1.0 + epsilon)
    return jnp.mean(jnp.minimum(ratio * advantages, clipped * advantages))


def clip_surrogate(config, terms: PolicyTerms):
    """``E[min(r A, clip(r, 1 - eps, 1 + eps) A)]`` (eq. 25-26), ``eps = config.epsilon``."""
    return clip_objective(terms.ratio, terms.advantages, config.epsilon)


CLIP = register_penalty(
    Penalty(
        name="clip",
        objective=clip_surrogate,
        fields=("epsilon",),
        summary="Clip-PPO: E[min(r A, clip(r, 1-eps, 1+eps) A)] (eq. 25-26)",
        tuning=("epsilon", (0.05, 0.1, 0.2, 0.3, 0.5)),
    )
)
