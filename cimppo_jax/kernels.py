"""The six kernels of Table I and the kernel-size rule (Algorithm 2, step 6).

Every kernel is a function ``kernel(d, sigma)`` of an element-wise difference ``d``
with ``u = d / sigma``. The printed Table I has two errata (NOTES.md section 3): it
writes ``min{., 0}`` where ``max{., 0}`` is meant, and its rectangular kernel ignores
``sigma``. We implement the intended kernels and keep the table's normalising
constants, because they set the scale of the penalty that ``alpha`` multiplies.

=============  ======================================  ==========
name           kappa(u)                                kappa(0)
=============  ======================================  ==========
epanechnikov   3/(4 sqrt 5) max(1 - u^2/5, 0)          0.3354
biweight       15/16 max(1 - u^2, 0)^2                 0.9375
triangular     max(1 - |u|, 0)                         1
laplace        exp(-|u|)                               1
gaussian       exp(-u^2 / 2)                           1
rectangular    1/2 if |u| < 1 else 0                   0.5
=============  ======================================  ==========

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

#: Kernels that are positive definite, for which CIM is a metric (Property 3 holds).
#: The triangular kernel is positive definite in one dimension (the case here: CIM applies
#: the kernel to scalar differences).
POSITIVE_DEFINITE_KERNELS = ("gaussian", "laplace", "triangular")

SIGMA_RULES = ("fixed", "silverman")


def get_kernel(name: str) -> Kernel:
    """Looks a kernel up by name, with an error that lists the valid names."""
    try:
        return KERNELS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown kernel {name!r}; valid kernels are {sorted(KERNELS)}") from None


def kernel_at_zero(name: str) -> float:
    """``kappa(0)`` of a named kernel: the square of the largest possible CIM."""
    return float(get_kernel(name)(jnp.zeros(()), 1.0))


def silverman_sigma(values, floor=0.1, scale=1.0):
    """Rule-of-thumb kernel size (Algorithm 2, step 6; NOTES.md section 3).

    ``sigma = max(scale * 1.06 * std(values) * N^(-1/5), floor)``, Silverman's rule, as
    used across the correntropy literature. The paper says "set sigma = 1 or estimate
    it" without a rule. Estimating it from the differences ``x - y`` gives 0 at the
    start of every update (the policies are equal then), so our reading estimates it
    from the *old* policy's values, with a floor. The result carries no gradient.
    """
    values = jax.lax.stop_gradient(jnp.asarray(values))
    n = values.size
    sigma = scale * 1.06 * jnp.std(values) * n ** (-0.2)
    return jnp.maximum(sigma, floor)
