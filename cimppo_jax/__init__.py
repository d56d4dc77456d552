"""cimppo-jax: CIM-PPO, KL-PPO and Clip-PPO in JAX.

The losses are pure functions you can import into your own JAX code::

    from cimppo_jax import policy_cim, cim_objective

Every public name below is importable from ``cimppo_jax``; each is loaded from its module on
first use (PEP 562), so importing a loss loads jax and chex, not flax, distrax or scipy.
"""

from __future__ import annotations

import importlib

# ``cim`` and ``gae`` name both a function and its module: bound here, after the module
# loads, the package attribute is the function (both modules need only jax and chex).
from cimppo_jax.cim import cim as cim
from cimppo_jax.gae import gae as gae

__version__ = "0.1.0"

#: The public API: name -> the module that defines it.
_EXPORTS = {
    "ESTIMATORS": "cimppo_jax.cim",
    "cim": "cimppo_jax.cim",
    "cim_squared": "cimppo_jax.cim",
    "correntropy": "cimppo_jax.cim",
    "policy_cim": "cimppo_jax.cim",
    "PENALTIES": "cimppo_jax.config",
    "PenaltyConfig": "cimppo_jax.config",
    "gae": "cimppo_jax.gae",
    "KERNEL_GAPS": "cimppo_jax.kernels",
    "KERNELS": "cimppo_jax.kernels",
    "POSITIVE_DEFINITE_KERNELS": "cimppo_jax.kernels",
    "SIGMA_RULES": "cimppo_jax.kernels",
    "component_sigma": "cimppo_jax.kernels",
    "get_kernel": "cimppo_jax.kernels",
    "kernel_at_zero": "cimppo_jax.kernels",
    "kernel_gap": "cimppo_jax.kernels",
    "kernel_sigma": "cimppo_jax.kernels",
    "silverman_sigma": "cimppo_jax.kernels",
    "gaussian_kl": "cimppo_jax.kl",
    "kl_asymmetry": "cimppo_jax.kl",
    "theorem1_term": "cimppo_jax.kl",
    "gaussian_entropy": "cimppo_jax.losses",
    "kernel_size": "cimppo_jax.losses",
    "policy_loss": "cimppo_jax.losses",
    "value_loss": "cimppo_jax.losses",
    "ActorCritic": "cimppo_jax.networks",
    "NetworkConfig": "cimppo_jax.networks",
    "policy_distribution": "cimppo_jax.networks",
    "RunningStats": "cimppo_jax.normalizer",
    "init_running_stats": "cimppo_jax.normalizer",
    "normalize": "cimppo_jax.normalizer",
    "update_running_stats": "cimppo_jax.normalizer",
    "adapt_kl_beta": "cimppo_jax.objectives",
    "cim_objective": "cimppo_jax.objectives",
    "clip_objective": "cimppo_jax.objectives",
    "kl_objective": "cimppo_jax.objectives",
    "Penalty": "cimppo_jax.penalties",
    "PolicyTerms": "cimppo_jax.penalties",
    "get_penalty": "cimppo_jax.penalties",
    "register_penalty": "cimppo_jax.penalties",
    "CIM_VARIANTS": "cimppo_jax.variants",
    "cim_variant": "cimppo_jax.variants",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'cimppo_jax' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
