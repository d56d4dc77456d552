"""The six kernels of Table I, their gaps ``kappa(0) - kappa(u)`` and the kernel-size rules.

Every kernel is a function ``kernel(d, sigma)`` of an element-wise difference ``d``
with ``u = d / sigma``. The printed Table I has two errata (docs/PAPER.md, section 5):
it writes ``min{., 0}`` where ``max{., 0}`` is meant, and its rectangular kernel ignores
``sigma``. We implement the intended kernels and keep the table's normalising
constants, because they set the scale of the penalty that ``alpha`` multiplies.

=============  ======================================  ==========  ===============================
name           kappa(u)                                kappa(0)    gap kappa(0) - kappa(u)
=============  ======================================  ==========  ===============================
epanechnikov   3/(4 sqrt 5) max(1 - u^2/5, 0)          0.3354      3/(4 sqrt 5) min(u^2/5, 1)
biweight       15/16 max(1 - u^2, 0)^2                 0.9375      15/16 t (2 - t), t = min(u^2, 1)
triangular     max(1 - |u|, 0)                         1           min(|u|, 1)
laplace        exp(-|u|)                               1           -expm1(-|u|)
gaussian       exp(-u^2 / 2)                           1           -expm1(-u^2 / 2)
rectangular    1/2 if |u| < 1 else 0                   0.5         1/2 if |u| >= 1 else 0
=============  ======================================  ==========  ===============================

The gaps are what CIM (eq. 36) needs. Computing them as ``kappa(0) - kappa(u)`` cancels:
in float32 it is exactly 0, value and gradient, for ``|u|`` below about 2-5e-4 (gaussian,
biweight, epanechnikov) and up to 25% off just above. The closed forms have no
subtraction of nearly equal numbers, so they are accurate to a few float ulps everywhere.

The rectangular kernel is flat almost everywhere, so its CIM has zero gradient almost
everywhere: it can measure a distance but cannot steer a policy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from types import MappingProxyType

import jax
import jax.numpy as jnp

Kernel = Callable[[jax.Array, jax.Array | float], jax.Array]

_EPANECHNIKOV_C = 3.0 / (4.0 * math.sqrt(5.0))


def _abs(u):
    # |u| with derivative sign(u), i.e. 0 at u == 0 (jnp.abs has derivative 1 there). The
    # kernels peak at 0, so 0 is the right subgradient: without it the squared CIM of the
    # triangular and Laplace kernels pushes equal policies apart in an arbitrary direction.
    return u * jnp.sign(u)


def epanechnikov(d, sigma=1.0):
    """Epanechnikov kernel (Table I): ``3/(4 sqrt 5) max(1 - u^2/5, 0)``."""
    u = d / sigma
    return _EPANECHNIKOV_C * jnp.maximum(1.0 - u**2 / 5.0, 0.0)


def biweight(d, sigma=1.0):
    """Biweight (quartic) kernel (Table I): ``15/16 max(1 - u^2, 0)^2``."""
    u = d / sigma
    return 15.0 / 16.0 * jnp.maximum(1.0 - u**2, 0.0) ** 2


def triangular(d, sigma=1.0):
    """Triangular kernel (Table I): ``max(1 - |u|, 0)``."""
    u = d / sigma
    return jnp.maximum(1.0 - _abs(u), 0.0)


def laplace(d, sigma=1.0):
    """Laplace kernel (Table I): ``exp(-|u|)``."""
    u = d / sigma
    return jnp.exp(-_abs(u))


def gaussian(d, sigma=1.0):
    """Gaussian kernel (Table I): ``exp(-u^2 / 2)``."""
    u = d / sigma
    return jnp.exp(-(u**2) / 2.0)


def rectangular(d, sigma=1.0):
    """Rectangular kernel (Table I, with the ``sigma`` the table omits): ``1/2 [|u| < 1]``."""
    u = d / sigma
    return jnp.where(jnp.abs(u) < 1.0, 0.5, 0.0) * jnp.ones_like(u)


KERNELS: Mapping[str, Kernel] = MappingProxyType(
    {
        "epanechnikov": epanechnikov,
        "biweight": biweight,
        "triangular": triangular,
        "laplace": laplace,
        "gaussian": gaussian,
        "rectangular": rectangular,
    }
)


# ----------------------------------------------------------------------------- gaps


def epanechnikov_gap(d, sigma=1.0):
    """``kappa(0) - kappa(u)`` of the Epanechnikov kernel: ``3/(4 sqrt 5) min(u^2/5, 1)``."""
    u = d / sigma
    return _EPANECHNIKOV_C * jnp.minimum(u**2 / 5.0, 1.0)


def biweight_gap(d, sigma=1.0):
    """``kappa(0) - kappa(u)`` of the biweight kernel: ``15/16 t (2 - t)``, ``t = min(u^2, 1)``.

    ``15/16 [1 - (1 - u^2)^2] = 15/16 u^2 (2 - u^2)`` inside the support, ``15/16`` outside.
    """
    u = d / sigma
    t = jnp.minimum(u**2, 1.0)
    return 15.0 / 16.0 * t * (2.0 - t)


def triangular_gap(d, sigma=1.0):
    """``kappa(0) - kappa(u)`` of the triangular kernel: ``min(|u|, 1)`` (subgradient 0 at 0)."""
    u = d / sigma
    return jnp.minimum(_abs(u), 1.0)


def _one_minus_exp_neg(t):
    # 1 - exp(-t) for t >= 0, accurate in value and derivative. -expm1(-t) keeps the value
    # for small t, but JAX differentiates expm1 as (expm1 + 1), which cancels for large t
    # (the gaussian slope would be 0 beyond |u| ~ 5.6 in float32). Past t = log 2 the
    # value is in [1/2, 1) and 1 - exp(-t) loses nothing, so each branch is used where
    # it is exact. Both branches are finite everywhere: no NaN leaks through the `where`.
    return jnp.where(t < math.log(2.0), -jnp.expm1(-t), 1.0 - jnp.exp(-t))


def laplace_gap(d, sigma=1.0):
    """``kappa(0) - kappa(u)`` of the Laplace kernel: ``-expm1(-|u|)`` (subgradient 0 at 0)."""
    u = d / sigma
    return _one_minus_exp_neg(_abs(u))


def gaussian_gap(d, sigma=1.0):
    """``kappa(0) - kappa(u)`` of the Gaussian kernel: ``-expm1(-u^2 / 2)``."""
    u = d / sigma
    return _one_minus_exp_neg(u**2 / 2.0)


def rectangular_gap(d, sigma=1.0):
    """``kappa(0) - kappa(u)`` of the rectangular kernel: ``1/2 [|u| >= 1]``."""
    u = d / sigma
    return jnp.where(jnp.abs(u) < 1.0, 0.0, 0.5) * jnp.ones_like(u)


#: ``kappa(0) - kappa(d / sigma)`` of every kernel of Table I, computed without cancellation.
KERNEL_GAPS: Mapping[str, Kernel] = MappingProxyType(
    {
        "epanechnikov": epanechnikov_gap,
        "biweight": biweight_gap,
        "triangular": triangular_gap,
        "laplace": laplace_gap,
        "gaussian": gaussian_gap,
        "rectangular": rectangular_gap,
    }
)

#: Kernels that are positive definite, for which CIM is a metric (Property 3 holds).
#: The triangular kernel is positive definite in one dimension (the case here: CIM applies
#: the kernel to scalar differences).
POSITIVE_DEFINITE_KERNELS = ("gaussian", "laplace", "triangular")

#: Kernel-size rules (Algorithm 2, steps 2 and 6), see :func:`kernel_sigma`.
SIGMA_RULES = ("fixed", "component", "silverman")


def _lookup(table, what, name):
    try:
        return table[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown {what} {name!r}; valid {what}s are {sorted(table)}") from None


def get_kernel(name: str) -> Kernel:
    """Looks a kernel up by name, with an error that lists the valid names."""
    return _lookup(KERNELS, "kernel", name)


def kernel_gap(name: str) -> Kernel:
    """The gap ``gap(d, sigma) = kappa(0) - kappa(d / sigma)`` of a named kernel.

    Closed forms (module table), accurate to a few ulps for every ``d``, non-negative, with
    gradient (or subgradient) 0 at ``d = 0``. This is the summand of ``CIM^2`` (eq. 36).
    """
    return _lookup(KERNEL_GAPS, "kernel", name)


def kernel_at_zero(name: str) -> float:
    """``kappa(0)`` of a named kernel: the square of the largest possible CIM."""
    return float(get_kernel(name)(jnp.zeros(()), 1.0))


# ----------------------------------------------------------------------------- kernel size


def component_sigma(std_old, floor=0.1, scale=1.0):
    """Per-component kernel size from the old policy's own spread (Algorithm 2, step 6).

    For ``[mean, std]`` differences of width ``2d`` (the ``"params"`` estimator) it returns
    ``max(scale * [s, s / sqrt 2], floor)``, shape ``[2d]``, with ``s_j`` the old policy's
    standard deviation in action dimension ``j`` averaged over every leading (state) axis.

    Why these scales: a mean step and a std step of one policy std are equally large
    changes of the action distribution, and with ``sigma = [s, s / sqrt 2]`` the gaussian
    ``CIM^2 = mean_i (D_i / sigma_i)^2 / 2 + O(D^4)`` is ``KL(pi_old || pi_new) / (2d)`` to
    second order (the Fisher metric of ``N(m, s^2)`` is ``diag(1/s^2, 2/s^2)``), exactly so
    when the std does not depend on the state (the default network). Unlike
    :func:`silverman_sigma` the result is a per-component average: it does not depend on
    how the states are laid out, nor on how many there are (no ``N^(-1/5)``), only on the
    distribution they come from. The ``"samples"`` estimator uses the first half, ``s``,
    the scale of an action (see :func:`cimppo_jax.policy_cim`). Carries no gradient.

    Args:
      std_old: ``[..., d]`` standard deviations of the old policy.
      floor: lower bound of every component.
      scale: multiplies the estimate before the floor (``PenaltyConfig.sigma``).
    """
    std_old = jax.lax.stop_gradient(jnp.asarray(std_old))
    if std_old.ndim < 1:
        raise ValueError(f"std_old must have a last (action) axis, got shape {std_old.shape}")
    s = jnp.mean(std_old.reshape(-1, std_old.shape[-1]), axis=0)
    sigma = scale * jnp.concatenate([s, s / math.sqrt(2.0)])
    return jnp.maximum(sigma, floor)


def silverman_sigma(values, floor=0.1, scale=1.0):
    """Silverman's rule on a pooled sample (the correntropy literature's rule of thumb).

    ``sigma = max(scale * 1.06 * std(values) * N^(-1/5), floor)`` with ``N = values.size``:
    one scalar from every number of ``values`` pooled together. On the old policy's
    ``[mean, std]`` over a minibatch of ``B`` states it pools two unrelated populations
    (means near 0, stds near 0.5-1) into one bimodal sample of ``N = 2 B d`` numbers, so the
    result measures the data layout more than the policy: for the same policy it halves
    from ``B = 64`` to ``B = 2048`` (``32^(1/5) = 2``), e.g. from 0.2 to 0.1. Kept as the
    ``"silverman"`` rule for comparison (docs/PAPER.md, section 5); :func:`component_sigma`
    is the layout-free rule. Carries no gradient.
    """
    values = jax.lax.stop_gradient(jnp.asarray(values))
    n = values.size
    sigma = scale * 1.06 * jnp.std(values) * n ** (-0.2)
    return jnp.maximum(sigma, floor)


def kernel_sigma(rule: str, mean_old, std_old, scale=1.0, floor=0.1):
    """The kernel size of a named rule (Algorithm 2, steps 2 and 6: "sigma = 1 or estimated").

    * ``"fixed"``: ``scale`` itself (``PenaltyConfig.sigma``, Algorithm 2's 1 by default).
    * ``"component"``: :func:`component_sigma` of ``std_old``, shape ``[2d]``.
    * ``"silverman"``: :func:`silverman_sigma` of the pooled ``concat([mean_old, std_old])``.

    Estimated from the old policy, not from the differences ``x - y``, which are all 0 at
    the start of every update (docs/PAPER.md, section 5). No gradient flows through it.
    """
    if rule == "fixed":
        return jnp.asarray(scale)
    if rule == "component":
        return component_sigma(std_old, floor=floor, scale=scale)
    if rule == "silverman":
        values = jnp.concatenate([mean_old, std_old], axis=-1)
        return silverman_sigma(values, floor=floor, scale=scale)
    raise ValueError(f"unknown sigma rule {rule!r}; valid sigma rules are {list(SIGMA_RULES)}")
