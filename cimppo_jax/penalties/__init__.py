"""PPO surrogates as a table: ``name -> Penalty`` (see :mod:`cimppo_jax.penalties.registry`).

Importing this package registers the built-in penalties, in this order. To add one, write a
module that calls :func:`register_penalty` and import it below.
"""

from cimppo_jax.penalties import clip, kl, cim, cim_taylor  # noqa: F401, I001  (registration order)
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
    "PAPER_PENALTIES",
    "PENALTIES",
    "Penalty",
    "PolicyTerms",
    "get_penalty",
    "register_penalty",
    "unregister_penalty",
]
