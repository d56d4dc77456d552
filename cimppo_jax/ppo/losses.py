"""One policy loss that looks its surrogate up in the penalty table, the value loss, the entropy.

Every loss takes an optional per-sample validity mask (``valid``/``weights``, 1 = real
experience). A masked sample weighs zero: the value loss and the diagnostics are weighted
means, and the policy loss neutralises it (advantage 0, new policy = old, so its term of
every registered surrogate, eq. 24-26 and Algorithm 2, is 0 and carries no gradient) and
rescales the penalty's batch mean by ``B / n_valid``: the mean over the valid samples.
Without a mask the computation is the plain batch mean, unchanged.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from cimppo_jax.divergences.cim import policy_cim
from cimppo_jax.divergences.kernels import kernel_sigma
from cimppo_jax.divergences.kl import gaussian_kl, kl_asymmetry, theorem1_term
from cimppo_jax.penalties import PolicyTerms, get_penalty
from cimppo_jax.penalties.config import PenaltyConfig


def kernel_size(config: PenaltyConfig, mean_old, std_old):
    """The kernel size used by CIM (docs/PAPER.md, section 5): ``config.sigma_rule`` applied.

    ``"fixed"``: ``config.sigma``; ``"component"``: a per-component scale from the old
    policy's std (independent of the batch layout), times ``config.sigma``; ``"silverman"``:
    Silverman's pooled rule. See :func:`cimppo_jax.divergences.kernels.kernel_sigma`.
    """
    return kernel_sigma(
        config.sigma_rule, mean_old, std_old, scale=config.sigma, floor=config.sigma_floor
    )


def policy_loss(
    config: PenaltyConfig,
    log_prob_new,
    log_prob_old,
    advantages,
    mean_old,
    std_old,
    mean_new,
    std_new,
    *,
    beta=None,
    key=None,
    valid=None,
):
    """Negated PPO surrogate of the configured penalty, and its diagnostics.

    The surrogate is ``PENALTIES[config.penalty].objective`` (see
    :mod:`cimppo_jax.penalties`); the built-in ones are

    * ``clip``: :func:`cimppo_jax.clip_objective` (eq. 25-26);
    * ``kl``: :func:`cimppo_jax.kl_objective` with ``KL(pi_old || pi_new)`` (eq. 24); ``beta``
      is KL-PPO's current coefficient (defaults to ``config.init_beta``; for any penalty,
      its ``Penalty.initial_coef``);
    * ``cim``: :func:`cimppo_jax.cim_objective` with ``policy_cim(old, new)`` (Algorithm 2).

    The old policy's parameters are treated as constants. Args are per-sample: log-probs
    and advantages ``[B]``, Gaussian parameters ``[B, d]``. ``valid`` (optional, ``[B]``,
    0/1): the samples that count (see the module docstring); ``None``: all of them.

    Returns:
      ``(loss, diagnostics)``; diagnostics hold ``approx_kl`` (the ``(r - 1) - log r``
      estimator), ``clip_fraction``, ``kl`` (analytic, old||new), ``cim``, ``sigma``,
      ``beta``, ``kl_asymmetry`` (``KL(old||new) - KL(new||old)``) and ``theorem1_term``
      (printed term, old over new std), all batch means without gradient, plus the
      penalty's own ``diagnostics`` if it has any.
    """
    spec = get_penalty(config.penalty)
    mean_old, std_old = jax.lax.stop_gradient(mean_old), jax.lax.stop_gradient(std_old)
    log_prob_old = jax.lax.stop_gradient(log_prob_old)
    scale, wmean = 1.0, jnp.mean
    if valid is not None:
        # A masked sample becomes one whose term is 0 in every surrogate (and whose
        # gradient `where` cuts): zero advantage, the new policy equal to the old.
        v = valid.astype(bool)
        advantages = jnp.where(v, advantages, 0.0)
        log_prob_new = jnp.where(v, log_prob_new, log_prob_old)
        mean_new = jnp.where(v[:, None], mean_new, mean_old)
        std_new = jnp.where(v[:, None], std_new, std_old)
        w = v.astype(log_prob_old.dtype)
        n_valid = jnp.maximum(jnp.sum(w), 1.0)
        scale = w.shape[0] / n_valid

        def wmean(x):  # the mean over the valid samples (and any trailing axes)
            per = jnp.mean(x.reshape(x.shape[:1] + (-1,)), axis=-1)
            return jnp.sum(per * w) / n_valid

    log_ratio = log_prob_new - log_prob_old
    ratio = jnp.exp(log_ratio)
    beta = jnp.asarray(spec.initial_coef(config, mean_old.shape[-1]) if beta is None else beta)

    kl = gaussian_kl(mean_old, std_old, mean_new, std_new)
    sigma = kernel_size(config, mean_old, std_old)
    cim_key = key
    if config.estimator == "samples" and key is None:
        if "estimator" in spec.fields:  # the surrogate reads the configured CIM
            raise ValueError(
                f"penalty {config.penalty!r} with estimator 'samples' needs a PRNG `key`"
            )
        cim_key = jax.random.PRNGKey(0)  # the CIM is only a diagnostic here
    cim_values = policy_cim(
        mean_old,
        std_old,
        mean_new,
        std_new,
        config.kernel,
        sigma,
        estimator=config.estimator,
        key=cim_key,
        num_samples=config.num_samples,
        squared=config.squared,
    )

    terms = PolicyTerms(
        ratio=ratio,
        advantages=advantages,
        mean_old=mean_old,
        std_old=std_old,
        mean_new=mean_new,
        std_new=std_new,
        kl=kl,
        cim=cim_values,
        coef=beta,
        key=key,
    )
    objective = spec.objective(config, terms)
    if valid is not None:
        objective = objective * scale

    sg = jax.lax.stop_gradient
    per_sample = jnp.ndim(sigma) > 0 and sigma.shape[0] == ratio.shape[0]
    diagnostics = {
        "approx_kl": wmean(sg((ratio - 1.0) - log_ratio)),
        "clip_fraction": wmean(sg(jnp.abs(ratio - 1.0) > config.epsilon).astype(jnp.float32)),
        "kl": wmean(sg(kl)),
        "cim": wmean(sg(cim_values)),
        "sigma": wmean(sg(sigma)) if per_sample else jnp.mean(sg(sigma)),
        "beta": sg(beta),
        "kl_asymmetry": wmean(sg(kl_asymmetry(mean_old, std_old, mean_new, std_new))),
        "theorem1_term": wmean(sg(theorem1_term(std_old, std_new))),
    }
    if spec.diagnostics is not None:  # batch means; a neutral sample adds 0 to them
        extra = spec.diagnostics(config, terms)
        diagnostics.update(jax.tree.map(lambda x: sg(x) * scale, extra))
    return -objective, diagnostics


def value_loss(values, returns, old_values=None, clip_epsilon=None, weights=None):
    """Critic loss ``1/2 E[(V(s) - R)^2]``, optionally clipped as in PPO implementations.

    With ``clip_epsilon``, ``V_clip = old + clip(V - old, -eps, eps)`` and the loss is
    ``1/2 E[max((V - R)^2, (V_clip - R)^2)]``. ``weights`` (optional, 0/1 per sample):
    the mean over the samples with weight 1.
    """
    err = (values - returns) ** 2
    if clip_epsilon is not None:
        if old_values is None:
            raise ValueError("a clipped value loss needs old_values")
        clipped = old_values + jnp.clip(values - old_values, -clip_epsilon, clip_epsilon)
        err = jnp.maximum(err, (clipped - returns) ** 2)
    if weights is not None:
        return 0.5 * jnp.sum(weights * err) / jnp.maximum(jnp.sum(weights), 1.0)
    return 0.5 * jnp.mean(err)


def gaussian_entropy(std):
    """Entropy of a diagonal Gaussian over the last axis: ``sum_i log(s_i sqrt(2 pi e))``."""
    return jnp.sum(jnp.log(std) + 0.5 * math.log(2.0 * math.pi * math.e), axis=-1)
