"""KL-PPO's surrogate (eq. 24) and Algorithm 1's adaptive beta as a registered penalty."""

from __future__ import annotations

from cimppo_jax.kl import gaussian_kl
from cimppo_jax.objectives import adapt_kl_beta, kl_objective
from cimppo_jax.penalties.registry import Penalty, PolicyTerms, register_penalty


def kl_surrogate(config, terms: PolicyTerms):
    """``E[r A - beta KL(pi_old || pi_new)]`` (eq. 24); ``beta`` is the carried coefficient."""
    return kl_objective(terms.ratio, terms.advantages, terms.kl, terms.coef)


def adapt_beta(config, beta, kl_after):
    """Algorithm 1: halve or double beta by the mean KL after the update, within bounds."""
    return adapt_kl_beta(beta, kl_after, config.d_targ, config.beta_min, config.beta_max)


KL = register_penalty(
    Penalty(
        name="kl",
        objective=kl_surrogate,
        fields=("d_targ", "init_beta", "beta_min", "beta_max"),
        summary="KL-PPO: E[r A - beta KL(old || new)] with Algorithm 1's adaptive beta (eq. 24)",
        adapt=adapt_beta,
        adapt_statistic=gaussian_kl,
        adapt_metric="kl_after_update",
    )
)
