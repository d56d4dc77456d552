"""CIM-PPO's surrogate (Section IV.B, Algorithm 2) as a registered penalty, and its named
variants: the paper's form and the forms of the authors' public code.

===========  ==================================================================  =====
name         penalty                                                             alpha
===========  ==================================================================  =====
squared      CIM^2 of the task's kernel, ``params`` estimator (the default form)   1
paper        ``sqrt`` CIM (eq. 36) of the task's kernel, ``params`` estimator:     1
             the paper's literal form
authors      the authors' ``CIM-1`` literally: ``mean(D^2 / 2)``, unbounded        5
             (:mod:`cimppo_jax.penalties.cim_quadratic`)
authors_gap  its bounded counterpart: squared gaussian CIM, ``params``              5
             (``-expm1(-D^2 / 2)``, ``= D^2 / 2`` to first order; the form of the
             gaussian-gap results under docs/results/)
authors2     the authors' ``CIM-2``: the second-order Taylor form                 5
             (:mod:`cimppo_jax.penalties.cim_taylor`)
samples      squared gaussian CIM of paired reparameterised samples               5
===========  ==================================================================  =====

Why ``squared`` is the default: near ``pi_old`` a smooth kernel's gap is ``c u^2`` (``c``:
1/2 gaussian, 15/8 biweight, 0.067 epanechnikov), so ``CIM^2`` is a quadratic penalty with
zero gradient at ``pi_old``, a trust region as KL's, while the paper's ``sqrt`` CIM is
``sqrt(c) RMS(u)``, a cone: when ``alpha sqrt(c)`` outweighs the surrogate's gradient the
best update is no update, and the policy never leaves ``pi_old`` (the triangular and
Laplace gaps are ``|u|``, so their ``sqrt`` CIM has infinite slope there). docs/PAPER.md,
section 6, has the analysis and docs/RESULTS.md the six kernels in both forms.

``D = concat(mean, std)_new - concat(mean, std)_old``, ``2d`` entries per state. ``sigma = 1``
in all of them (Algorithm 2; the authors' code). The authors average per-dimension terms:
their surrogate is the mean of the ``d`` per-dimension ratios, which scales their alpha by
``d`` relative to the joint ratio's surrogate used here (the sum of the per-dimension terms
to first order), and their penalty the mean over the ``2d`` entries, ``1 / (2d)`` of a sum
(:mod:`cimppo_jax.penalties.cim_quadratic`). The authors' code also has a third, "no
approximation" branch that adds ``+alpha * kappa``; that pushes the two policies apart (a
sign error), documented in docs/PAPER.md, section 11, and not reproduced.
Algorithm 1's adaptive rule on alpha is the penalty ``cim_adaptive``
(:mod:`cimppo_jax.penalties.cim_adaptive`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp

from cimppo_jax.penalties.labels import Label, label_of_variant, named_penalty, register_label
from cimppo_jax.penalties.registry import Penalty, PolicyTerms, check_batch, register_penalty

if TYPE_CHECKING:
    from cimppo_jax.penalties.config import PenaltyConfig


#: The CIM weight an equal-budget comparison tunes: 5 points, geometric from 0.01 to 30.
ALPHA_GRID = (0.01, 0.074, 0.55, 4.1, 30.0)


def cim_objective(ratio, advantages, cim_values, alpha):
    """CIM-PPO surrogate (Section IV.B, before Algorithm 2; CIM of eq. 36).

    ``E[r A - alpha CIM(pi_old(.|s), pi_new(.|s))]``, with ``alpha`` fixed (Table III: 1).
    ``ratio``, ``advantages`` and ``cim_values`` are per-sample arrays of one shape;
    ``alpha`` a scalar.
    """
    check_batch(
        "cim_objective",
        (ratio, advantages, cim_values),
        ("ratio", "advantages", "cim_values"),
        {"alpha": alpha},
    )
    return jnp.mean(ratio * advantages - alpha * cim_values)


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
        tuning=("alpha", ALPHA_GRID),
    )
)

#: The variant the sweep's ``--penalty cim`` runs unless ``--cim-variant`` names another.
DEFAULT_CIM_VARIANT = "squared"

#: ``name -> PenaltyConfig fields`` (``kernel`` of ``squared`` and ``paper`` is the task's,
#: given by the caller). Each is a run label (:mod:`cimppo_jax.penalties.labels`): ``cim``
#: for the default form, ``cim_<name>`` for the others.
CIM_VARIANTS = {
    "squared": dict(penalty="cim", squared=True, estimator="params", alpha=1.0, sigma=1.0),
    "paper": dict(penalty="cim", squared=False, estimator="params", alpha=1.0, sigma=1.0),
    # The quadratic reads alpha only; the other fields make the logged ``cim`` diagnostic
    # the squared gaussian CIM, the quadratic's bounded counterpart.
    "authors": dict(
        penalty="cim_quadratic",
        kernel="gaussian",
        squared=True,
        estimator="params",
        alpha=5.0,
        sigma=1.0,
    ),
    "authors_gap": dict(
        penalty="cim", kernel="gaussian", squared=True, estimator="params", alpha=5.0, sigma=1.0
    ),
    "authors2": dict(penalty="cim_taylor", kernel="gaussian", alpha=5.0, sigma=1.0),
    "samples": dict(
        penalty="cim", kernel="gaussian", squared=True, estimator="samples", alpha=5.0, sigma=1.0
    ),
}

#: The variants that are entries of the equal-budget comparison, each in place of its
#: penalty's own label (the authors' CIM-1 stands for ``cim_quadratic``).
_ENTRIES = ("paper", "authors")

for _name, _fields in CIM_VARIANTS.items():
    _fields = dict(_fields)
    register_label(
        Label(
            name="cim" if _name == DEFAULT_CIM_VARIANT else f"cim_{_name}",
            penalty=_fields.pop("penalty"),
            fields=_fields,
            variant=_name,
            per_kernel=True,
            entry=True if _name in _ENTRIES else None,
            title="" if _name == DEFAULT_CIM_VARIANT else f"CIM-PPO, {_name} variant",
        )
    )


def cim_variant(name: str, kernel: str = "gaussian", **overrides) -> PenaltyConfig:
    """The :class:`~cimppo_jax.PenaltyConfig` of a named variant (see the module table).

    ``kernel`` is used by variants that do not fix one (``squared``, ``paper``: pass the
    task's kernel).
    ``overrides`` (e.g. ``alpha=0.1``) replace the variant's fields, as explicit flags do.
    """
    return named_penalty(label_of_variant(name), kernel, **overrides)


def variant_of(config: PenaltyConfig) -> str | None:
    """The name of the variant ``config`` is exactly (any kernel for ``paper``), else ``None``."""
    for name, fields in CIM_VARIANTS.items():
        if all(getattr(config, k) == v for k, v in fields.items()):
            return name
    return None


def frozen_hint(config: PenaltyConfig) -> str:
    """What to change when a run's policy does not move (:mod:`cimppo_jax.runs.frozen`)."""
    from cimppo_jax.penalties.switch import member_name

    if member_name(config) == "cim" and not config.squared:
        return (
            "The square-root CIM (the paper's form) has a dead zone there (docs/PAPER.md): "
            "use the squared CIM (--squared, the default form) or a smaller --alpha."
        )
    return "Lower the penalty's coefficient or raise the learning rate."
