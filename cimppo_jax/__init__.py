"""cimppo-jax: CIM-PPO, KL-PPO and Clip-PPO in JAX.

The losses are pure functions you can import into your own JAX code::

    from cimppo_jax import policy_cim, cim_objective
"""

from cimppo_jax.cim import ESTIMATORS, cim, cim_squared, correntropy, policy_cim
from cimppo_jax.config import PENALTIES, PenaltyConfig
from cimppo_jax.gae import gae
from cimppo_jax.kernels import (
    KERNEL_GAPS,
    KERNELS,
    POSITIVE_DEFINITE_KERNELS,
    SIGMA_RULES,
    component_sigma,
    get_kernel,
    kernel_at_zero,
    kernel_gap,
    kernel_sigma,
    silverman_sigma,
)
from cimppo_jax.kl import gaussian_kl, kl_asymmetry, theorem1_term
from cimppo_jax.losses import gaussian_entropy, kernel_size, policy_loss, value_loss
from cimppo_jax.networks import ActorCritic, NetworkConfig, policy_distribution
from cimppo_jax.normalizer import (
    RunningStats,
    init_running_stats,
    normalize,
    update_running_stats,
)
from cimppo_jax.objectives import adapt_kl_beta, cim_objective, clip_objective, kl_objective
from cimppo_jax.penalties import Penalty, PolicyTerms, get_penalty, register_penalty
from cimppo_jax.variants import CIM_VARIANTS, cim_variant

__version__ = "0.1.0"

__all__ = [
    "ESTIMATORS",
    "KERNELS",
    "KERNEL_GAPS",
    "PENALTIES",
    "POSITIVE_DEFINITE_KERNELS",
    "SIGMA_RULES",
    "CIM_VARIANTS",
    "ActorCritic",
    "NetworkConfig",
    "Penalty",
    "PenaltyConfig",
    "PolicyTerms",
    "RunningStats",
    "adapt_kl_beta",
    "cim",
    "cim_objective",
    "cim_squared",
    "cim_variant",
    "clip_objective",
    "component_sigma",
    "correntropy",
    "gae",
    "gaussian_entropy",
    "gaussian_kl",
    "get_kernel",
    "get_penalty",
    "init_running_stats",
    "kernel_at_zero",
    "kernel_gap",
    "kernel_sigma",
    "kernel_size",
    "kl_asymmetry",
    "kl_objective",
    "normalize",
    "policy_cim",
    "policy_distribution",
    "policy_loss",
    "register_penalty",
    "silverman_sigma",
    "theorem1_term",
    "update_running_stats",
    "value_loss",
]
