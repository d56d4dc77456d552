"""The authors' second CIM form (their code's ``CIM-2``) as a registered penalty.

The public PyTorch code of the paper's authors penalises, with ``D = concat(mean, std)_new -
concat(mean, std)_old`` per state (docs/PAPER.md, section 11),

    CIM-2 = 1 / (sqrt(2 pi) sigma) * (D^2 / 2 - (D^2 / 2)^2 / 2),

averaged over the batch and the ``2d`` entries: the second-order Taylor expansion of the
gaussian kernel's ``kappa(0) - kappa(D)``, with the gaussian density's normalisation. Here
``D`` is measured in units of ``sigma`` (``u = D / sigma``), which is their form at their
``sigma = 1``. Unlike the CIM it is not bounded below: it turns negative for ``|u| > 2``.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from cimppo_jax.penalties.labels import Label, register_label
from cimppo_jax.penalties.registry import Penalty, PolicyTerms, register_penalty


def taylor2_gaussian_cim(mean_old, std_old, mean_new, std_new, sigma=1.0):
    """Per state: ``mean_i (x_i - x_i^2 / 2) / (sqrt(2 pi) sigma)``, ``x = u^2 / 2``, ``[B]``."""
    d = jnp.concatenate([mean_new - mean_old, std_new - std_old], axis=-1)
    x = 0.5 * (d / sigma) ** 2
    return jnp.mean(x - 0.5 * x**2, axis=-1) / (math.sqrt(2.0 * math.pi) * sigma)


def cim_taylor_surrogate(config, terms: PolicyTerms):
    """``E[r A - alpha CIM-2(pi_old, pi_new)]`` with the authors' CIM-2 (module docstring)."""
    penalty = taylor2_gaussian_cim(
        terms.mean_old, terms.std_old, terms.mean_new, terms.std_new, config.sigma
    )
    return jnp.mean(terms.ratio * terms.advantages - config.alpha * penalty)


CIM_TAYLOR = register_penalty(
    Penalty(
        name="cim_taylor",
        objective=cim_taylor_surrogate,
        fields=("alpha", "sigma"),
        summary="the authors' CIM-2: second-order Taylor form of the gaussian CIM^2",
    )
)

# Its legend in plots, as a CIM form.
register_label(Label("cim_taylor", "cim_taylor", title="CIM-PPO, taylor variant"))
