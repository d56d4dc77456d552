"""Shared by test_kernels.py and test_cim.py: Table I written out in NumPy, the kernels'
constants, small jitted entry points and test data."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from cimppo_jax import (
    KERNELS,
    POSITIVE_DEFINITE_KERNELS,
    cim,
    cim_squared,
    correntropy,
    policy_cim,
)

NAMES = sorted(KERNELS)

# Jitted once per kernel and shape: one small compilation is much cheaper than running the
# same code eagerly, which compiles every primitive on its first use. XLA's CPU backend
# optimisation (LLVM) dominates the compile time of such tiny programs and buys nothing at
# these sizes, so it is turned down for these jits only.
fast_jit = functools.partial(jax.jit, compiler_options={"xla_backend_optimization_level": 0})
_cim = fast_jit(cim, static_argnames="kernel")
_cim_sq = fast_jit(cim_squared, static_argnames="kernel")
_corr = fast_jit(correntropy, static_argnames="kernel")
_pcim = fast_jit(policy_cim, static_argnames=("kernel", "estimator", "num_samples", "squared"))
NON_PD_KERNELS = sorted(set(KERNELS) - set(POSITIVE_DEFINITE_KERNELS))

# docs/PAPER.md, section 5: the intended Table I (max instead of the printed min, sigma in the
# rectangular kernel), written out independently in NumPy float64.
_C_EPA = 3.0 / (4.0 * math.sqrt(5.0))
REFERENCE = {
    "epanechnikov": lambda u: _C_EPA * np.maximum(1.0 - u**2 / 5.0, 0.0),
    "biweight": lambda u: 15.0 / 16.0 * np.maximum(1.0 - u**2, 0.0) ** 2,
    "triangular": lambda u: np.maximum(1.0 - np.abs(u), 0.0),
    "laplace": lambda u: np.exp(-np.abs(u)),
    "gaussian": lambda u: np.exp(-(u**2) / 2.0),
    "rectangular": lambda u: np.where(np.abs(u) < 1.0, 0.5, 0.0),
}
KAPPA0 = {
    "epanechnikov": 0.3354,
    "biweight": 0.9375,
    "triangular": 1.0,
    "laplace": 1.0,
    "gaussian": 1.0,
    "rectangular": 0.5,
}
# Half-width of the support in units of sigma (None: unbounded support).
SUPPORT = {
    "epanechnikov": math.sqrt(5.0),
    "biweight": 1.0,
    "triangular": 1.0,
    "laplace": None,
    "gaussian": None,
    "rectangular": 1.0,
}


def pair(seed, shape, scale=1.0):
    # NumPy data: generating it with jax.random would compile the PRNG for every shape.
    rng = np.random.default_rng(seed)
    x, y = (scale * rng.normal(size=shape).astype(np.float32) for _ in range(2))
    return jnp.asarray(x), jnp.asarray(y)
