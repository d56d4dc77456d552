"""CIM-PPO with an adaptive alpha: Algorithm 1's beta rule applied to the CIM's weight.

The surrogate is ``E[r A - alpha_t CIM^2(pi_old, pi_new)]`` (Section IV.B with the squared
gaussian CIM of the ``"params"`` estimator, the authors' measure: docs/PAPER.md, sections 6
and 11) whose ``alpha_t`` is carried between updates like KL-PPO's beta (Algorithm 1):
after each update, with ``c`` the mean CIM^2 over the batch between the policies before
and after it,

    alpha <- alpha / 2  if c < cim_target / 1.5,
    alpha <- alpha * 2  if c > 1.5 cim_target,

clipped to ``[alpha_min, alpha_max]``. It starts at KL-PPO's starting beta carried through
``CIM^2 ~ KL / (2d)`` (below): ``alpha_0 = 2 d init_beta`` (:func:`initial_alpha`; 4 for
``d = 4`` at Table III's ``init_beta = 0.5``), so both adaptive penalties start their first
update at the same strength. Its coefficient is ``PenaltyConfig.cim_target`` (traced: a
sweep can grid it). The carried
alpha is logged as ``beta`` (the carried coefficient of any adaptive penalty) and ``c`` as
``cim_after_update``; it lives in the learner state, so checkpoints resume it.

The kernel size is always the ``"component"`` rule's (``sigma`` times the old policy's
std per component, floored at ``sigma_floor``; :func:`~cimppo_jax.component_sigma`),
whatever ``sigma_rule`` says: then ``CIM^2 ~ KL(pi_old || pi_new) / (2d)`` to second
order, so a target CIM^2 is a target KL and the measure scales with the policy's std.
With a fixed kernel it would not: ``CIM^2 = mean_i D_i^2 / 2 + O(D^4)`` over the ``2d``
entries of ``D = concat(mean, std)_new - concat(mean, std)_old``, which for a mean step of
KL ``k`` of a policy of std ``s`` is ``s^2 k / (2d)``: as the policy sharpens, the same
target allows ever larger KL steps (on Pendulum-v1, 300k steps, 2 seeds: per-update KL
grew to 30 with the fixed kernel).

To second order, a mean step ``delta`` of a component of std ``s`` (kernel size ``s``) costs
``CIM^2 = (delta / s)^2 / (4d)`` against ``KL = (delta / s)^2 / 2``, and a relative std step
``e`` (kernel size ``s / sqrt 2``) costs ``e^2 / (2d)`` against ``KL = e^2``: both
``KL / (2d)``, which tests/test_cim_adaptive.py checks for ``d = 1`` to ``4``.

:data:`TARGET_GRID`, the comparison's 5 points: ``CIM^2 ~ KL / (2d)``, so targets 1e-4 to
1e-2 are per-update KLs of 2e-4 to 2e-2 at ``d = 1`` (Pendulum) and 8e-4 to 8e-2 at
``d = 4`` (BipedalWalker), around KL-PPO's d_targ grid (0.003 to 0.3), geometric in
steps of ``sqrt 10`` as d_targ's.
"""

from __future__ import annotations

from cimppo_jax.divergences.cim import policy_cim
from cimppo_jax.divergences.kernels import kernel_sigma
from cimppo_jax.penalties.cim import cim_objective
from cimppo_jax.penalties.kl import adapt_kl_beta
from cimppo_jax.penalties.labels import Label, register_label
from cimppo_jax.penalties.registry import Penalty, PolicyTerms, register_penalty

#: The target CIM^2 an equal-budget comparison tunes: 5 points, 1e-4 to 1e-2 (docstring).
TARGET_GRID = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2)


def adaptive_cim(config, mean_old, std_old, mean_new, std_new):
    """The squared gaussian CIM of the ``[mean, std]`` parameters per state, ``[...]``: the
    penalised quantity and the adaptation's measure (kernel size: the component rule)."""
    sigma = kernel_sigma(
        "component", mean_old, std_old, scale=config.sigma, floor=config.sigma_floor
    )
    return policy_cim(
        mean_old, std_old, mean_new, std_new, "gaussian", sigma, estimator="params", squared=True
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


def initial_alpha(config, action_size):
    """The adaptive alpha before the first update: ``2 d init_beta``.

    KL-PPO's first penalty is ``init_beta KL``; with ``CIM^2 ~ KL / (2d)`` for a mean step
    (module docstring), ``alpha_0 CIM^2`` is the same penalty when ``alpha_0 = 2 d init_beta``.
    """
    return 2.0 * action_size * config.init_beta


CIM_ADAPTIVE = register_penalty(
    Penalty(
        name="cim_adaptive",
        objective=cim_adaptive_surrogate,
        fields=(
            "cim_target",
            "init_beta",
            "alpha_min",
            "alpha_max",
            "sigma",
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

# Its legend in plots, as a CIM form.
register_label(Label("cim_adaptive", "cim_adaptive", title="CIM-PPO, adaptive variant"))
