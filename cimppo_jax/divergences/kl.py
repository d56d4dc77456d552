"""KL divergence of diagonal Gaussians and the asymmetry of Section III.D / Appendix A.

Errata (docs/PAPER.md, section 8): the multivariate KL printed in Appendix A swaps
``|S1|/|S2|`` and ``tr(S1^-1 S2)``; the copy of the asymmetry in III.D drops a factor
``(s1^2 - s2^2)``; Theorem 1's printed left-hand term is the *negative* of the true
equal-mean asymmetry. We implement the correct formulas and the printed term as printed.
"""

from __future__ import annotations

import chex
import jax.numpy as jnp


def _check_gaussians(name, *arrays):
    # Trace-time checks (no runtime cost): one shape for all, with a last (dimension) axis.
    chex.assert_equal_shape(
        list(arrays), custom_message=f"{name}: means and stds must share one shape [..., d]"
    )
    chex.assert_axis_dimension_gteq(
        arrays[0], -1, 1, custom_message=f"{name}: the last axis holds the d >= 1 dimensions"
    )


def gaussian_kl(mean_p, std_p, mean_q, std_q):
    """KL(p || q) of diagonal Gaussians, summed over the last axis (Appendix A, corrected).

    ``KL = sum_i [log(sq_i / sp_i) + (sp_i^2 + (mp_i - mq_i)^2) / (2 sq_i^2) - 1/2]``,
    i.e. ``1/2 [log(|S2|/|S1|) + tr(S2^-1 S1) + (m2-m1)^T S2^-1 (m2-m1) - n]`` (eq. 22).

    Args:
      mean_p, std_p, mean_q, std_q: ``[..., d]`` parameters, all of the same shape.

    Returns:
      Array of shape ``mean_p.shape[:-1]``.
    """
    _check_gaussians("gaussian_kl", mean_p, std_p, mean_q, std_q)
    var_ratio = (std_p / std_q) ** 2
    mahalanobis = ((mean_p - mean_q) / std_q) ** 2
    return 0.5 * jnp.sum(var_ratio + mahalanobis - 1.0 - jnp.log(var_ratio), axis=-1)


def kl_asymmetry(mean_p, std_p, mean_q, std_q):
    """``KL(p||q) - KL(q||p)`` of diagonal Gaussians (Appendix A's final form).

    Per dimension: ``log((s2/s1)^2) + (s1^2 - s2^2)((m1-m2)^2 + s1^2 + s2^2) / (2 s1^2 s2^2)``,
    summed over the last axis; ``p = N(m1, s1^2)``, ``q = N(m2, s2^2)``.
    """
    _check_gaussians("kl_asymmetry", mean_p, std_p, mean_q, std_q)
    v1, v2 = std_p**2, std_q**2
    dm2 = (mean_p - mean_q) ** 2
    per_dim = jnp.log(v2 / v1) + (v1 - v2) * (dm2 + v1 + v2) / (2.0 * v1 * v2)
    return jnp.sum(per_dim, axis=-1)


def theorem1_term(std_1, std_2):
    """The left-hand sum of Theorem 1, as printed.

    ``sum_i log(h_i^2 exp((1 - h_i^4) / (2 h_i^2)))`` with ``h_i = sigma_1,ii / sigma_2,ii``.
    With equal means the true asymmetry is
    ``KL(pi1||pi2) - KL(pi2||pi1) = sum_i [(h_i^4 - 1)/(2 h_i^2) - 2 log h_i]``, which is
    ``-theorem1_term`` (docs/PAPER.md, section 8). Computed in log space:
    ``sum_i [2 log h_i + (1 - h_i^4) / (2 h_i^2)]``.
    """
    _check_gaussians("theorem1_term", std_1, std_2)
    h = std_1 / std_2
    return jnp.sum(2.0 * jnp.log(h) + (1.0 - h**4) / (2.0 * h**2), axis=-1)
