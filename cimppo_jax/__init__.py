"""cimppo-jax: CIM-PPO, KL-PPO and Clip-PPO in JAX.

The losses are pure functions you can import into your own JAX code::

    from cimppo_jax import policy_cim, cim_objective

Every public name below is importable from ``cimppo_jax``; each is loaded from its module on
first use (PEP 562), so importing a loss loads jax and chex, not flax, distrax or scipy.

Layout: ``divergences/`` (kernels, CIM, KL: pure math), ``penalties/`` (the table of PPO
surrogates), ``ppo/`` (the shared core: configs, networks, GAE, losses, the update),
``brax/`` (the fused trainer), ``gym/`` (the host adapter), ``runs/`` (the loop, logs,
checkpoints), ``analysis/`` (results of run directories).
"""

from __future__ import annotations

from cimppo_jax._lazy import lazy_exports

__version__ = "0.1.0"

#: The public API: name -> the module that defines it.
_EXPORTS = {
    "ESTIMATORS": "cimppo_jax.divergences.cim",
    "cim": "cimppo_jax.divergences.cim",
    "cim_squared": "cimppo_jax.divergences.cim",
    "correntropy": "cimppo_jax.divergences.cim",
    "policy_cim": "cimppo_jax.divergences.cim",
    "PENALTIES": "cimppo_jax.penalties",
    "PenaltyConfig": "cimppo_jax.penalties.config",
    "gae": "cimppo_jax.ppo.gae",
    "KERNEL_GAPS": "cimppo_jax.divergences.kernels",
    "KERNELS": "cimppo_jax.divergences.kernels",
    "POSITIVE_DEFINITE_KERNELS": "cimppo_jax.divergences.kernels",
    "SIGMA_RULES": "cimppo_jax.divergences.kernels",
    "component_sigma": "cimppo_jax.divergences.kernels",
    "get_kernel": "cimppo_jax.divergences.kernels",
    "kernel_at_zero": "cimppo_jax.divergences.kernels",
    "kernel_gap": "cimppo_jax.divergences.kernels",
    "kernel_sigma": "cimppo_jax.divergences.kernels",
    "silverman_sigma": "cimppo_jax.divergences.kernels",
    "gaussian_kl": "cimppo_jax.divergences.kl",
    "kl_asymmetry": "cimppo_jax.divergences.kl",
    "theorem1_term": "cimppo_jax.divergences.kl",
    "gaussian_entropy": "cimppo_jax.ppo.losses",
    "kernel_size": "cimppo_jax.ppo.losses",
    "policy_loss": "cimppo_jax.ppo.losses",
    "value_loss": "cimppo_jax.ppo.losses",
    "ActorCritic": "cimppo_jax.ppo.networks",
    "NetworkConfig": "cimppo_jax.ppo.networks",
    "policy_distribution": "cimppo_jax.ppo.networks",
    "RunningStats": "cimppo_jax.ppo.normalizer",
    "init_running_stats": "cimppo_jax.ppo.normalizer",
    "normalize": "cimppo_jax.ppo.normalizer",
    "update_running_stats": "cimppo_jax.ppo.normalizer",
    "adapt_kl_beta": "cimppo_jax.penalties",
    "adapt_cim_alpha": "cimppo_jax.penalties",
    "cim_quadratic_objective": "cimppo_jax.penalties",
    "quadratic_cim": "cimppo_jax.penalties",
    "cim_objective": "cimppo_jax.penalties",
    "clip_objective": "cimppo_jax.penalties",
    "kl_objective": "cimppo_jax.penalties",
    "Penalty": "cimppo_jax.penalties",
    "PolicyTerms": "cimppo_jax.penalties",
    "get_penalty": "cimppo_jax.penalties",
    "register_penalty": "cimppo_jax.penalties",
    "CIM_VARIANTS": "cimppo_jax.penalties.cim",
    "Policy": "cimppo_jax.policy",
    "load_exported": "cimppo_jax.policy",
    "load_policy": "cimppo_jax.policy",
    "cim_variant": "cimppo_jax.penalties.cim",
    "Label": "cimppo_jax.penalties.labels",
    "labels": "cimppo_jax.penalties.labels",
    "named_penalty": "cimppo_jax.penalties.labels",
    "register_label": "cimppo_jax.penalties.labels",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
