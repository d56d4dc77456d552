"""CIM-PPO's surrogate (Section IV.B, Algorithm 2) as a registered penalty."""

from __future__ import annotations

from cimppo_jax.objectives import cim_objective
from cimppo_jax.penalties.registry import Penalty, PolicyTerms, register_penalty


def cim_surrogate(config, terms: PolicyTerms):
    """``E[r A - alpha CIM(pi_old(.|s), pi_new(.|s))]`` (Algorithm 2), ``alpha`` fixed."""
    return cim_objective(terms.ratio, terms.advantages, terms.cim, config.alpha)


CIM = register_penalty(
    Penalty(
        name="cim",
        objective=cim_surrogate,
        fields=(
            "alpha",
            "kernel",
            "sigma",
            "sigma_rule",
            "sigma_floor",
            "estimator",
            "num_samples",
            "squared",
        ),
        summary="CIM-PPO: E[r A - alpha CIM(old, new)] (Section IV.B, Algorithm 2)",
    )
)
