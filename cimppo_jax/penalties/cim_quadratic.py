"""The authors' first CIM form (their code's default ``CIM-1``), literally, as a penalty.

The public PyTorch code of the paper's authors (docs/PAPER.md, section 11) penalises, with
``D = concat(mean, std)_new - concat(mean, std)_old`` per state (``2d`` entries),

    CIM-1 = mean over the batch and the 2d entries of D^2 / 2,

and minimises ``-(mean(r A) - alpha CIM-1)`` with ``alpha = 5``. ``D^2 / 2`` is the first
Taylor term of the gaussian kernel's gap ``kappa(0) - kappa(D) = -expm1(-D^2 / 2)`` (at
their ``sigma = 1``, which this form does not read), but unlike the gap it has no bound:
the gap's slope ``D exp(-D^2 / 2)`` peaks at ``|D| = 1`` and vanishes beyond, the
quadratic's ``D`` keeps growing, so only the quadratic pulls a policy that has moved far
back. ``cim_variant("authors")`` is this form; ``cim_variant("authors_gap")`` the bounded
gap (the squared gaussian CIM) that the project used under the name ``authors`` before.

Averaging: the authors take the mean, not the sum, over the ``2d`` entries (a factor
``1 / (2d)`` on alpha relative to a sum), and their surrogate is the mean over the ``d``
per-dimension ratios ``r_j = pi_new(a_j|s) / pi_old(a_j|s)`` (their ``log_prob`` is not
summed over the action). Near ``r = 1`` the joint ratio ``r = prod_j r_j`` has
``r - 1 = sum_j (r_j - 1)`` to first order, so their surrogate is ``1 / d`` of the joint
one: relative to a surrogate of the joint ratio, which this project uses (Algorithm 2),
their alpha 5 weighs like ``5 d``. Here, as in the project's other surrogates, ``r`` is
the joint ratio and ``alpha`` multiplies the mean over the ``2d`` entries.
"""

from __future__ import annotations

import jax.numpy as jnp

from cimppo_jax.penalties.labels import Label, register_label
from cimppo_jax.penalties.registry import Penalty, PolicyTerms, check_batch, register_penalty


def quadratic_cim(mean_old, std_old, mean_new, std_new):
    """The authors' ``CIM-1`` per state: ``mean_i D_i^2 / 2`` over the ``2d`` entries of
    ``D = concat(mean, std)_new - concat(mean, std)_old``; ``[..., d]`` in, ``[...]`` out."""
    d = jnp.concatenate([mean_new - mean_old, std_new - std_old], axis=-1)
    return jnp.mean(0.5 * d**2, axis=-1)


def cim_quadratic_objective(ratio, advantages, quadratic, alpha):
    """The authors' CIM-1 surrogate (their ``learn_cim``; docs/PAPER.md, section 11).

    ``E[r A - alpha CIM-1]`` with ``CIM-1 = mean(D^2 / 2)`` per state (see
    :func:`quadratic_cim`); their ``alpha`` is 5. ``ratio``, ``advantages`` and
    ``quadratic`` are per-sample arrays of one shape; ``alpha`` a scalar.
    """
    check_batch(
        "cim_quadratic_objective",
        (ratio, advantages, quadratic),
        ("ratio", "advantages", "quadratic"),
        {"alpha": alpha},
    )
    return jnp.mean(ratio * advantages - alpha * quadratic)


def cim_quadratic_surrogate(config, terms: PolicyTerms):
    """``E[r A - alpha mean(D^2 / 2)]``: the authors' literal CIM-1 (module docstring)."""
    quadratic = quadratic_cim(terms.mean_old, terms.std_old, terms.mean_new, terms.std_new)
    return cim_quadratic_objective(terms.ratio, terms.advantages, quadratic, config.alpha)


CIM_QUADRATIC = register_penalty(
    Penalty(
        name="cim_quadratic",
        objective=cim_quadratic_surrogate,
        fields=("alpha",),
        summary="the authors' CIM-1 literally: E[r A - alpha mean(D^2 / 2)], unbounded",
        # The comparison's grid: wider than CIM's, since the gaussian-gap form's optimum
        # on Pendulum lay at or beyond its grid's top (alpha 30, a side check near 100).
        tuning=("alpha", (0.1, 1.0, 10.0, 100.0, 1000.0)),
    )
)

# Its legend in plots, as a CIM form.
register_label(Label("cim_quadratic", "cim_quadratic", title="CIM-PPO, quadratic variant"))
