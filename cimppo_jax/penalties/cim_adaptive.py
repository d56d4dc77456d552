"""CIM-PPO with an adaptive alpha: Algorithm 1's beta rule applied to the CIM's weight.

The surrogate is ``E[r A - alpha_t CIM^2(pi_old, pi_new)]`` (Section IV.B with the squared
gaussian CIM of the ``"params"`` estimator, the authors' measure: docs/PAPER.md, sections 6
and 11) whose ``alpha_t`` is carried between updates like KL-PPO's beta (Algorithm 1):
after each update, with ``c`` the mean CIM^2 over the batch between the policies before
and after it,

    alpha <- alpha / 2  if c < cim_target / 1.5,
    alpha <- alpha * 2  if c > 1.5 cim_target,

clipped to ``[alpha_min, alpha_max]``. It starts at ``PenaltyConfig.alpha``; its
coefficient is ``PenaltyConfig.cim_target`` (traced: a sweep can grid it). The carried
alpha is logged as ``beta`` (the carried coefficient of any adaptive penalty) and ``c`` as
``cim_after_update``; it lives in the learner state, so checkpoints resume it.

The kernel size follows ``sigma_rule``: ``"fixed"`` (``sigma``, 1 by default, the
authors') or ``"component"``, with which ``CIM^2 ~ KL(pi_old || pi_new) / (2d)`` to
second order (:func:`~cimppo_jax.component_sigma`), so a target CIM^2 is a target KL.
With the fixed kernel ``CIM^2 = mean_i D_i^2 / 2 + O(D^4)`` over the ``2d`` entries of
``D = concat(mean, std)_new - concat(mean, std)_old``; for a mean step of KL ``k`` of a
policy of std ``s`` that is ``s^2 k / (2d)``.

:data:`TARGET_GRID`, the comparison's 5 points, comes from that: KL-PPO's d_targ grid is
0.003-0.3 (a healthy PPO update moves the policy by a KL of 0.003-0.03), the tasks have
``d = 1`` (Pendulum) to 6 and their policies ``s`` of 1 down to about 0.3, so
``s^2 / (2d)`` is 1/2 to 1/130, about 1/30 in the middle (``s = 0.6, d = 4-6``): the d_targ
grid divided by 30 is 1e-4 to 1e-2, geometric in steps of ``sqrt 10`` as d_targ's.
"""

from __future__ import annotations

from cimppo_jax.divergences.cim import policy_cim
from cimppo_jax.divergences.kernels import kernel_sigma
from cimppo_jax.penalties.cim import cim_objective
from cimppo_jax.penalties.kl import adapt_kl_beta
from cimppo_jax.penalties.registry import Penalty, PolicyTerms, register_penalty

#: The target CIM^2 an equal-budget comparison tunes: 5 points, 1e-4 to 1e-2 (docstring).
TARGET_GRID = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2)


def adaptive_cim(config, mean_old, std_old, mean_new, std_new):
    """The squared gaussian CIM of the ``[mean, std]`` parameters per state, ``[...]``: the
    penalised quantity and the adaptation's measure (kernel size by ``config.sigma_rule``)."""
    sigma = kernel_sigma(
        config.sigma_rule, mean_old, std_old, scale=config.sigma, floor=config.sigma_floor
    )
    return policy_cim(
        mean_old, std_old, mean_new, std_new, "gaussian", sigma, "params", squared=True
    )


def adapt_cim_alpha(alpha, cim, cim_target, alpha_min=1e-3, alpha_max=1e4):
    """Algorithm 1's adaptive coefficient, for the CIM's alpha.

    Halve alpha if ``cim < cim_target / 1.5``, double it if ``cim > 1.5 cim_target``, then
    clip it to ``[alpha_min, alpha_max]``: :func:`~cimppo_jax.adapt_kl_beta`'s rule, with the
    mean CIM^2 over the batch after the update in the place of the mean KL.
    """
    return adapt_kl_beta(alpha, cim, cim_target, alpha_min, alpha_max)


def cim_adaptive_surrogate(config, terms: PolicyTerms):
    """``E[r A - alpha_t CIM^2(pi_old, pi_new)]``; ``alpha_t`` is the carried coefficient."""
    penalty = adaptive_cim(config, terms.mean_old, terms.std_old, terms.mean_new, terms.std_new)
    return cim_objective(terms.ratio, terms.advantages, penalty, terms.coef)


def adapt_alpha(config, alpha, cim_after):
    """Algorithm 1's rule on alpha by the mean CIM^2 after the update, within bounds."""
    return adapt_cim_alpha(alpha, cim_after, config.cim_target, config.alpha_min, config.alpha_max)


def initial_alpha(config):
    """The adaptive alpha before the first update: ``config.alpha``."""
    return config.alpha


CIM_ADAPTIVE = register_penalty(
    Penalty(
        name="cim_adaptive",
        objective=cim_adaptive_surrogate,
        fields=(
            "cim_target",
            "alpha",
            "alpha_min",
            "alpha_max",
            "sigma",
            "sigma_rule",
            "sigma_floor",
        ),
        summary="CIM-PPO with Algorithm 1's rule on alpha: E[r A - alpha_t CIM^2(old, new)]",
        tuning=("cim_target", TARGET_GRID),
        adapt=adapt_alpha,
        adapt_statistic=adaptive_cim,
        adapt_metric="cim_after_update",
        init=initial_alpha,
    )
)
