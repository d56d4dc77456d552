"""PPO surrogates as a table: ``name -> Penalty`` (see :mod:`cimppo_jax.penalties.registry`).

Each module owns one surrogate: its objective (the paper's equation), its registration and,
for CIM, its named variants. Importing this package registers the built-in penalties, in
this order; a new one is a module that calls :func:`register_penalty`, imported below.
"""

# Registration order: clip, kl, cim, cim_taylor, cim_quadratic, cim_adaptive.
from cimppo_jax.penalties import clip, kl, cim, cim_taylor  # noqa: F401, I001
from cimppo_jax.penalties import cim_quadratic, cim_adaptive  # noqa: F401, I001
from cimppo_jax.penalties.cim import CIM_VARIANTS, cim_objective, cim_variant, variant_of
from cimppo_jax.penalties.cim_adaptive import adapt_cim_alpha
from cimppo_jax.penalties.cim_quadratic import cim_quadratic_objective, quadratic_cim
from cimppo_jax.penalties.clip import clip_objective
from cimppo_jax.penalties.kl import adapt_kl_beta, kl_objective
from cimppo_jax.penalties.labels import (
    Label,
    get_label,
    label_of_variant,
    labels,
    named_penalty,
    register_label,
    unregister_label,
)
from cimppo_jax.penalties.registry import (
    PENALTIES,
    Penalty,
    PolicyTerms,
    get_penalty,
    register_penalty,
    unregister_penalty,
)

#: The three surrogates the paper compares (what a sweep's ``--penalty all`` runs).
PAPER_PENALTIES = ("clip", "kl", "cim")

__all__ = [
    "CIM_VARIANTS",
    "Label",
    "PAPER_PENALTIES",
    "PENALTIES",
    "Penalty",
    "PolicyTerms",
    "adapt_cim_alpha",
    "adapt_kl_beta",
    "cim_objective",
    "cim_quadratic_objective",
    "cim_variant",
    "clip_objective",
    "get_label",
    "get_penalty",
    "kl_objective",
    "label_of_variant",
    "labels",
    "named_penalty",
    "quadratic_cim",
    "register_label",
    "register_penalty",
    "unregister_label",
    "unregister_penalty",
    "variant_of",
]
