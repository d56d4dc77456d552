"""Correntropy and the Correntropy Induced Metric (eq. 33-36; Liu et al. 2007).

The sample correntropy of paired samples is ``V = mean_i kappa(x_i - y_i)`` (eq. 34's
sample estimator; eq. 35 is the Gaussian kernel's Taylor series) and
``CIM(x, y) = sqrt(kappa(0) - V)`` (eq. 36, whose ``V_sigma(0)`` means ``kappa(0)``).

The square root has an infinite slope at 0, and the new policy equals the old one at the
first minibatch of every update, so a naive ``sqrt`` yields NaN gradients exactly where
training starts. :func:`cim` keeps the value exact and defines the gradient at ``x == y``
as 0 (a subgradient of ``|.|``-like cones), finite everywhere.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cimppo_jax.kernels import get_kernel

ESTIMATORS = ("params", "samples")


def _safe_sqrt(z):
    # Double `where`: the value is exactly sqrt(z) and the gradient at z == 0 is 0
    # instead of inf * 0 = NaN.
    positive = z > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, z, 1.0)), 0.0)


def correntropy(x, y, kernel="gaussian", sigma=1.0):
    """Sample correntropy (eq. 34) over the last axis: ``mean_i kappa_sigma(x_i - y_i)``."""
    k = get_kernel(kernel)
    return jnp.mean(k(x - y, sigma), axis=-1)


def cim_squared(x, y, kernel="gaussian", sigma=1.0):
    """``CIM^2 = kappa_sigma(0) - mean_i kappa_sigma(x_i - y_i)`` over the last axis.

    Clamped at 0 against round-off; smooth wherever the kernel is.
    """
    k = get_kernel(kernel)
    d = jnp.asarray(x) - jnp.asarray(y)
    # mean_i [kappa(0) - kappa(d_i)] = kappa(0) - V: element-wise, so an array `sigma`
    # broadcasts the same way in both terms, and the result is exactly 0 wherever
    # kappa(d_i) == kappa(0) (no rounding of the mean to cancel).
    gap = k(jnp.zeros_like(d, dtype=jnp.result_type(d, float)), sigma) - k(d, sigma)
    return jnp.maximum(jnp.mean(gap, axis=-1), 0.0)


def cim(x, y, kernel="gaussian", sigma=1.0):
    """Liu's sample CIM over the last axis (eq. 36).

    ``CIM(x, y) = sqrt(kappa_sigma(0) - (1/N) sum_i kappa_sigma(x_i - y_i))``, with shape
    ``x.shape[:-1]``. Symmetric, 0 iff ``x == y`` (for kernels peaked at 0) and within
    ``[0, sqrt(kappa(0))]`` (Properties 1-2). The value is exact and the gradient finite
    everywhere, including at ``x == y`` where it is defined as 0.

    Args:
      x, y: arrays of the same shape; the last axis holds the N paired samples.
      kernel: a name from :data:`cimppo_jax.KERNELS`.
      sigma: kernel size, a scalar or an array broadcastable to ``x``.
    """
    return _safe_sqrt(cim_squared(x, y, kernel, sigma))


def policy_cim(
    mean_old,
    std_old,
    mean_new,
    std_new,
    kernel="gaussian",
    sigma=1.0,
    estimator="params",
    key=None,
    num_samples=8,
    squared=False,
):
    """CIM between two diagonal-Gaussian policies, one value per state (the CIM-PPO penalty).

    The paper's surrogate ``E[r A - alpha CIM(pi_old, pi_new)]`` does not say what the
    random variables X and Y are for two policies (NOTES.md section 2). Two readings:

    * ``estimator="params"`` (the authors' public code): ``x = [mean_old, std_old]`` and
      ``y = [mean_new, std_new]``, CIM over those 2d numbers.
    * ``estimator="samples"``: paired reparameterised actions with shared noise,
      ``x_k = mean_old + std_old e_k``, ``y_k = mean_new + std_new e_k``,
      ``e_k ~ N(0, I)``, CIM over the K*d differences. Needs ``key``.

    ``squared=True`` returns CIM^2 (the authors' code penalises ``kappa(0) - kappa`` without
    the root), which is smooth at 0.

    Args:
      mean_old, std_old, mean_new, std_new: ``[..., d]`` parameters of the two policies.
      kernel: a name from :data:`cimppo_jax.KERNELS`.
      sigma: kernel size (scalar or broadcastable).
      estimator: ``"params"`` or ``"samples"``.
      key: PRNG key, needed by ``"samples"``.
      num_samples: K, samples per state for ``"samples"``.
      squared: return CIM^2 instead of CIM.

    Returns:
      Array of shape ``mean_old.shape[:-1]``.
    """
    if estimator == "params":
        x = jnp.concatenate([mean_old, std_old], axis=-1)
        y = jnp.concatenate([mean_new, std_new], axis=-1)
    elif estimator == "samples":
        if key is None:
            raise ValueError("estimator='samples' needs a PRNG `key`")
        shape = (num_samples,) + jnp.shape(mean_old)
        eps = jax.random.normal(key, shape, dtype=jnp.result_type(mean_old, float))
        x = jnp.moveaxis(mean_old + std_old * eps, 0, -2)
        y = jnp.moveaxis(mean_new + std_new * eps, 0, -2)
        x = x.reshape(x.shape[:-2] + (-1,))
        y = y.reshape(y.shape[:-2] + (-1,))
    else:
        raise ValueError(
            f"unknown estimator {estimator!r}; valid estimators are {list(ESTIMATORS)}"
        )
    return cim_squared(x, y, kernel, sigma) if squared else cim(x, y, kernel, sigma)
