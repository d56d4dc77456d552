"""Clip-PPO's surrogate (eq. 25-26) as a registered penalty."""

from __future__ import annotations

from cimppo_jax.objectives import clip_objective
from cimppo_jax.penalties.registry import Penalty, PolicyTerms, register_penalty


def clip_surrogate(config, terms: PolicyTerms):
    """``E[min(r A, clip(r, 1 - eps, 1 + eps) A)]`` (eq. 25-26), ``eps = config.epsilon``."""
    return clip_objective(terms.ratio, terms.advantages, config.epsilon)


CLIP = register_penalty(
    Penalty(
        name="clip",
        objective=clip_surrogate,
        fields=("epsilon",),
        summary="Clip-PPO: E[min(r A, clip(r, 1-eps, 1+eps) A)] (eq. 25-26)",
    )
)
