"""Named CIM-PPO variants: the paper's form and the forms of the authors' public code.

=========  ====================================================================  =====
name       penalty                                                               alpha
=========  ====================================================================  =====
paper      ``sqrt`` CIM (eq. 36) of the task's kernel, ``params`` estimator        1
authors    the authors' ``CIM-1``: squared gaussian CIM, ``params``               5
           (``mean(D^2 / 2)`` to first order)
authors2   the authors' ``CIM-2``: the second-order Taylor form                   5
           (:mod:`cimppo_jax.penalties.cim_taylor`)
samples    squared gaussian CIM of paired reparameterised samples                 5
=========  ====================================================================  =====

``sigma = 1`` in all of them (Algorithm 2; the authors' code). The authors' code also has a
third, "no approximation" branch that adds ``+alpha * kappa``; that pushes the two policies
apart (a sign error) and is documented in docs/PAPER.md, section 11, not reproduced.
"""

from __future__ import annotations

from cimppo_jax.config import PenaltyConfig, check_choice

#: ``name -> PenaltyConfig fields`` (``kernel`` of ``paper`` is the task's, given by the caller).
CIM_VARIANTS = {
    "paper": dict(penalty="cim", squared=False, estimator="params", alpha=1.0, sigma=1.0),
    "authors": dict(
        penalty="cim", kernel="gaussian", squared=True, estimator="params", alpha=5.0, sigma=1.0
    ),
    "authors2": dict(penalty="cim_taylor", kernel="gaussian", alpha=5.0, sigma=1.0),
    "samples": dict(
        penalty="cim", kernel="gaussian", squared=True, estimator="samples", alpha=5.0, sigma=1.0
    ),
}


def cim_variant(name: str, kernel: str = "gaussian", **overrides) -> PenaltyConfig:
    """The :class:`~cimppo_jax.PenaltyConfig` of a named variant (see the module table).

    ``kernel`` is used by variants that do not fix one (``paper``: pass the task's kernel).
    ``overrides`` (e.g. ``alpha=0.1``) replace the variant's fields, as explicit flags do.
    """
    check_choice("cim variant", name, tuple(CIM_VARIANTS))
    fields = {"kernel": kernel, **CIM_VARIANTS[name], **overrides}
    return PenaltyConfig(**fields)


def variant_of(config: PenaltyConfig) -> str | None:
    """The name of the variant ``config`` is exactly (any kernel for ``paper``), else ``None``."""
    for name, fields in CIM_VARIANTS.items():
        if all(getattr(config, k) == v for k, v in fields.items()):
            return name
    return None
