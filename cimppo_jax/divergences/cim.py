"""Correntropy and the Correntropy Induced Metric (eq. 33-36; Liu et al. 2007).

The sample correntropy of paired samples is ``V = mean_i kappa(x_i - y_i)`` (eq. 34's
sample estimator; eq. 35 is the Gaussian kernel's Taylor series) and
``CIM(x, y) = sqrt(kappa(0) - V)`` (eq. 36, whose ``V_sigma(0)`` means ``kappa(0)``).

``kappa(0) - V`` is computed as ``mean_i gap(x_i - y_i)`` with the closed-form gaps of
:data:`~cimppo_jax.KERNEL_GAPS`: subtracting ``V`` from ``kappa(0)`` in float32 gives
exactly 0, value and gradient, for differences below about ``3e-4 sigma``, which is where
a PPO update starts. The gaps are accurate to a few ulps for every difference.

The square root has an infinite slope at 0, and the new policy equals the old one at the
first minibatch of every update, so a naive ``sqrt`` yields NaN gradients exactly where
training starts. :func:`cim` defines the gradient at ``x == y`` as 0 (a subgradient of
``|.|``-like cones), finite everywhere.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from cimppo_jax.divergences.kernels import get_kernel, kernel_gap

ESTIMATORS = ("params", "samples")


def _safe_sqrt(z):
    # Double `where`: the value is sqrt(z) and the gradient at z == 0 is 0 instead of
    # inf * 0 = NaN.
    positive = z > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, z, 1.0)), 0.0)


def _check_pair(name, x, y, sigma):
    # Trace-time shape checks (no runtime cost): x and y pair up element by element, the
    # last axis holds N >= 1 samples, and sigma broadcasts to them without growing them.
    chex.assert_equal_shape([x, y], custom_message=f"{name}: x and y must have the same shape")
    chex.assert_axis_dimension_gteq(
        x, -1, 1, custom_message=f"{name}: the last axis holds the N >= 1 paired samples"
    )
    chex.assert_is_broadcastable(
        jnp.shape(sigma), jnp.shape(x), custom_message=f"{name}: sigma must broadcast to x"
    )


def correntropy(x, y, kernel="gaussian", sigma=1.0):
    """Sample correntropy (eq. 34) over the last axis: ``mean_i kappa_sigma(x_i - y_i)``."""
    x, y = jnp.asarray(x), jnp.asarray(y)
    _check_pair("correntropy", x, y, sigma)
    return jnp.mean(get_kernel(kernel)(x - y, sigma), axis=-1)


def cim_squared(x, y, kernel="gaussian", sigma=1.0):
    """``CIM^2 = kappa_sigma(0) - mean_i kappa_sigma(x_i - y_i)`` over the last axis (eq. 36).

    Computed as ``mean_i gap_sigma(x_i - y_i)`` with the kernel's closed-form gap
    ``kappa(0) - kappa(u)`` (:func:`~cimppo_jax.kernel_gap`): no cancellation, so the
    value and gradient keep float precision down to the smallest differences. Non-negative,
    exactly 0 at ``x == y`` with gradient 0 there; smooth wherever the kernel is.

    Args:
      x, y: arrays of the same shape ``[..., N]``; the last axis holds the N paired samples.
      kernel: a name from :data:`cimppo_jax.KERNELS`.
      sigma: kernel size, a scalar or an array broadcastable to ``x`` (e.g. ``[N]``).

    Returns:
      Array of shape ``x.shape[:-1]``.
    """
    x, y = jnp.asarray(x), jnp.asarray(y)
    _check_pair("cim_squared", x, y, sigma)
    # Element-wise, so an array `sigma` acts per sample.
    return jnp.mean(kernel_gap(kernel)(x - y, sigma), axis=-1)


def cim(x, y, kernel="gaussian", sigma=1.0):
    """Liu's sample CIM over the last axis (eq. 36).

    ``CIM(x, y) = sqrt(kappa_sigma(0) - (1/N) sum_i kappa_sigma(x_i - y_i))``, with shape
    ``x.shape[:-1]``. Symmetric, 0 iff ``x == y`` (for kernels peaked at 0) and within
    ``[0, sqrt(kappa(0))]`` (Properties 1-2). The value is the square root of
    :func:`cim_squared` (no cancellation) and the gradient is finite everywhere, including
    at ``x == y`` where it is defined as 0.

    Args:
      x, y: arrays of the same shape ``[..., N]``; the last axis holds the N paired samples.
      kernel: a name from :data:`cimppo_jax.KERNELS`.
      sigma: kernel size, a scalar or an array broadcastable to ``x``.
    """
    x, y = jnp.asarray(x), jnp.asarray(y)
    _check_pair("cim", x, y, sigma)
    return _safe_sqrt(cim_squared(x, y, kernel, sigma))


def _samples_sigma(sigma, d, num_samples):
    # The sample differences are actions, laid out as [..., K * d] (k major, j minor). A
    # per-dimension sigma [..., d], or a [mean, std] sigma [..., 2d] (whose mean half is the
    # action scale, see kernels.component_sigma), is repeated over the K samples.
    width = sigma.shape[-1] if sigma.ndim else 1
    if width == 1:
        return sigma
    if width == 2 * d:
        sigma = sigma[..., :d]
    elif width != d:
        raise ValueError(
            f"policy_cim: sigma's last axis is {width}; with estimator='samples' it must be "
            f"1, d = {d} (per action dimension) or 2d = {2 * d} ([mean, std] layout)"
        )
    return jnp.tile(sigma, (1,) * (sigma.ndim - 1) + (num_samples,))


def policy_cim(
    mean_old,
    std_old,
    mean_new,
    std_new,
    kernel="gaussian",
    sigma=1.0,
    *,
    estimator="params",
    key=None,
    num_samples=8,
    squared=False,
):
    """CIM between two diagonal-Gaussian policies, one value per state (the CIM-PPO penalty).

    The paper's surrogate ``E[r A - alpha CIM(pi_old, pi_new)]`` (Section IV.B, eq. 36) does
    not say what the random variables X and Y are for two policies (docs/PAPER.md,
    section 6). Two readings:

    * ``estimator="params"`` (the authors' public code): ``x = [mean_old, std_old]`` and
      ``y = [mean_new, std_new]``, CIM over those 2d numbers.
    * ``estimator="samples"``: paired reparameterised actions with shared noise,
      ``x_k = mean_old + std_old e_k``, ``y_k = mean_new + std_new e_k``,
      ``e_k ~ N(0, I)``, CIM over the K*d differences. Needs ``key``.

    ``squared=True`` returns CIM^2, which is smooth at 0 for the smooth kernels. (The
    authors' code has no root either, but only the gaussian kernel: its ``CIM-1``,
    :func:`cimppo_jax.cim_variant` ``("authors")``, is the gaussian CIM^2 to first order,
    ``cim_variant("authors_gap")``.)

    Args:
      mean_old, std_old, mean_new, std_new: ``[..., d]`` parameters of the two policies, all
        of the same shape.
      kernel: a name from :data:`cimppo_jax.KERNELS`.
      sigma: kernel size: a scalar, or an array whose last axis is 1 or ``2d`` in the
        ``[mean, std]`` layout (e.g. :func:`~cimppo_jax.component_sigma`), with
        leading axes broadcastable to the states. For ``"samples"`` the mean half (the
        action scale) is used, or a last axis of ``d``, repeated over the K samples.
      estimator: ``"params"`` or ``"samples"``.
      key: PRNG key, needed by ``"samples"``.
      num_samples: K, samples per state for ``"samples"``.
      squared: return CIM^2 instead of CIM.

    Returns:
      Array of shape ``mean_old.shape[:-1]``.
    """
    chex.assert_equal_shape(
        [mean_old, std_old, mean_new, std_new],
        custom_message="policy_cim: mean_old, std_old, mean_new, std_new must share one shape",
    )
    chex.assert_axis_dimension_gteq(
        mean_old, -1, 1, custom_message="policy_cim: the last axis holds the d >= 1 action dims"
    )
    sigma = jnp.asarray(sigma)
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
        sigma = _samples_sigma(sigma, jnp.shape(mean_old)[-1], num_samples)
    else:
        raise ValueError(
            f"unknown estimator {estimator!r}; valid estimators are {list(ESTIMATORS)}"
        )
    return cim_squared(x, y, kernel, sigma) if squared else cim(x, y, kernel, sigma)
