"""Table I kernels, the kernel-size rule, the CIM (eq. 33-36) and its Properties 1-3."""

import decimal
import functools
import math
import warnings

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax import (
    ESTIMATORS,
    KERNELS,
    POSITIVE_DEFINITE_KERNELS,
    cim,
    cim_squared,
    correntropy,
    get_kernel,
    kernel_at_zero,
    policy_cim,
    silverman_sigma,
)
from cimppo_jax.divergences.kernels import (
    KERNEL_GAPS,
    SIGMA_RULES,
    component_sigma,
    kernel_gap,
    kernel_sigma,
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


def _pair(seed, shape, scale=1.0):
    # NumPy data: generating it with jax.random would compile the PRNG for every shape.
    rng = np.random.default_rng(seed)
    x, y = (scale * rng.normal(size=shape).astype(np.float32) for _ in range(2))
    return jnp.asarray(x), jnp.asarray(y)


# --------------------------------------------------------------------------- Table I


@pytest.mark.parametrize("name", NAMES)
def test_kernel_at_zero_matches_table_i(name):
    assert kernel_at_zero(name) == pytest.approx(KAPPA0[name], abs=5e-5)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("sigma", [0.5, 1.0, 2.5])
def test_kernel_values_match_corrected_table_i(name, sigma):
    u = np.linspace(-4.0, 4.0, 161)
    # Skip |u| == 1 exactly for the rectangular kernel's discontinuity against float rounding.
    u = u[~np.isclose(np.abs(u), 1.0)]
    got = np.asarray(get_kernel(name)(jnp.asarray(u * sigma, jnp.float32), sigma))
    np.testing.assert_allclose(got, REFERENCE[name](u), rtol=1e-5, atol=1e-6)
    assert np.all(got >= 0.0), "kernels are non-negative (the printed min{., 0} is an erratum)"
    assert np.all(got <= kernel_at_zero(name) + 1e-6), "kappa(0) is the maximum"


@pytest.mark.parametrize("name", [n for n in NAMES if SUPPORT[n] is not None])
def test_kernel_zero_outside_support(name):
    sigma = 1.7
    edge = SUPPORT[name] * sigma
    k = get_kernel(name)
    outside = jnp.asarray([edge * 1.0001, edge * 1.5, edge * 10.0, -edge * 1.0001, -edge * 3.0])
    np.testing.assert_array_equal(np.asarray(k(outside, sigma)), 0.0)
    inside = jnp.asarray([0.0, edge * 0.5, -edge * 0.99])
    assert np.all(np.asarray(k(inside, sigma)) > 0.0)


@pytest.mark.parametrize("name", NAMES)
def test_kernel_gradient_zero_at_peak(name):
    """kappa peaks at 0, so its (sub)gradient there is 0, also for the |u| cusps."""
    k = get_kernel(name)
    g = jax.grad(lambda d: k(d, 1.0))(jnp.zeros(()))
    assert float(g) == 0.0
    if name in ("triangular", "laplace"):  # cusps: the one-sided slopes are about -1
        assert float(jax.grad(lambda d: k(d, 1.0))(jnp.asarray(1e-3))) < -0.9


def test_rectangular_respects_sigma():
    k = get_kernel("rectangular")
    # The printed table uses |x - y| < 1 whatever sigma is; the intended kernel scales.
    assert float(k(jnp.asarray(1.5), 2.0)) == 0.5
    assert float(k(jnp.asarray(1.5), 1.0)) == 0.0
    assert float(k(jnp.asarray(0.4), 0.5)) == 0.5
    assert float(k(jnp.asarray(0.6), 0.5)) == 0.0
    # Flat almost everywhere: zero gradient, so it cannot steer a policy.
    g = jax.grad(lambda d: k(d, 1.0))(jnp.asarray(0.3))
    assert float(g) == 0.0


def test_unbounded_kernels_strictly_positive():
    d = jnp.linspace(-6.0, 6.0, 25)
    for name in ("laplace", "gaussian"):
        assert np.all(np.asarray(get_kernel(name)(d, 1.0)) > 0.0)


def test_get_kernel_unknown_name():
    with pytest.raises(ValueError) as err:
        get_kernel("cosine")
    msg = str(err.value)
    assert "'cosine'" in msg
    for name in NAMES:
        assert name in msg


# --------------------------------------------------------------------------- gaps


def _decimal_gap_and_slope(name, u):
    """``kappa(0) - kappa(u)`` and its derivative in u, from Table I directly (40 digits).

    Independent of the closed forms under test: the subtraction is done as written, at a
    precision where it cannot cancel (float64 would not do: ``1 - exp(-u^2/2)`` in float64
    is 2% off at u = 1e-7).
    """
    with decimal.localcontext() as ctx:
        ctx.prec = 40
        u = decimal.Decimal(float(u))  # exact: u is a float32 value
        a, sign = abs(u), (u > 0) - (u < 0)
        one = decimal.Decimal(1)
        c_epa = decimal.Decimal(3) / (4 * decimal.Decimal(5).sqrt())
        if name == "epanechnikov":
            k, dk = (c_epa * (1 - u * u / 5), -c_epa * 2 * u / 5) if a * a < 5 else (0, 0)
            k0 = c_epa
        elif name == "biweight":
            c = decimal.Decimal(15) / 16
            k, dk = (c * (1 - u * u) ** 2, -c * 4 * u * (1 - u * u)) if a < 1 else (0, 0)
            k0 = c
        elif name == "triangular":
            k, dk = (1 - a, -sign) if a < 1 else (0, 0)
            k0 = one
        elif name == "laplace":
            k, dk, k0 = (-a).exp(), -sign * (-a).exp(), one
        elif name == "gaussian":
            k, dk, k0 = (-u * u / 2).exp(), -u * (-u * u / 2).exp(), one
        else:  # rectangular
            k, dk, k0 = (decimal.Decimal("0.5") if a < 1 else 0), 0, decimal.Decimal("0.5")
        return float(k0 - k), float(-dk)


# |d| / sigma on a log grid from 1e-7 to 10, both signs; float32 values.
GAP_GRID = np.concatenate([-np.logspace(-7, 1, 81), np.logspace(-7, 1, 81)]).astype(np.float32)


def _gap_reference(name, sigma):
    """Float32 differences d = u sigma, and the reference gap and d(gap)/dd at them."""
    sigma = float(np.float32(sigma))
    d = (GAP_GRID.astype(np.float64) * sigma).astype(np.float32)
    u = d.astype(np.float64) / sigma  # the float32 d is what the code sees
    ref = np.array([_decimal_gap_and_slope(name, ui) for ui in u])
    value, slope = ref[:, 0], ref[:, 1] / sigma
    edge = SUPPORT[name]
    near_edge = np.zeros(u.shape, bool) if edge is None else np.isclose(np.abs(u), edge, 1e-5)
    return jnp.asarray(d), sigma, value, slope, near_edge


def _assert_rel(got, ref, what):
    """``got == ref`` to 1e-5 relative; exactly where ``ref`` is 0 (flat or at the peak)."""
    got, ref = np.asarray(got, np.float64), np.asarray(ref, np.float64)
    zero = ref == 0.0
    np.testing.assert_array_equal(got[zero], 0.0, err_msg=f"{what}: exact zeros")
    np.testing.assert_allclose(got[~zero], ref[~zero], rtol=1e-5, atol=0, err_msg=what)


@fast_jit
def _all_gaps(d, sigma):
    # Every kernel in one compilation: the gaps, and the value and gradient of cim_squared
    # and cim, each element of d as its own row of N = 1 sample (y = 0).
    out = {}
    x, y = d[:, None], jnp.zeros((d.size, 1))
    for name in NAMES:
        gap = lambda v, name=name: kernel_gap(name)(v, sigma)
        sq = lambda a, name=name: jnp.sum(cim_squared(a, y, name, sigma))
        root = lambda a, name=name: jnp.sum(cim(a, y, name, sigma))
        out[name] = (
            gap(d),
            jax.vmap(jax.grad(gap))(d),
            cim_squared(x, y, name, sigma),
            jax.grad(sq)(x)[:, 0],
            cim(x, y, name, sigma),
            jax.grad(root)(x)[:, 0],
        )
    return out


@pytest.mark.parametrize("sigma", [1.0, 0.7])
def test_gap_and_cim_match_high_precision_reference(sigma):
    """float32 kappa(0) - kappa(d) and CIM keep their relative precision for tiny |d|.

    Subtracting kappa(d) from kappa(0) in float32 gives exactly 0, value and gradient, for
    |d| below about 3e-4 sigma (gaussian, biweight, epanechnikov) and is up to 25% off just
    above; the closed-form gaps do not cancel. Where the exact gradient is 0 (outside the
    support, the rectangular kernel) it must be exactly 0; at support edges (kinks) the
    gradient is not compared.
    """
    refs = {name: _gap_reference(name, sigma) for name in NAMES}
    d, sigma32 = refs[NAMES[0]][:2]
    results = _all_gaps(d, sigma32)
    for name in NAMES:
        _, _, value, slope, near_edge = refs[name]
        gap, dgap, sq, dsq, root, droot = results[name]
        _assert_rel(gap, value, f"{name} gap")
        _assert_rel(sq, value, f"{name} cim_squared")
        _assert_rel(root, np.sqrt(value), f"{name} cim")
        keep = ~near_edge
        _assert_rel(np.asarray(dgap)[keep], slope[keep], f"{name} d gap")
        _assert_rel(np.asarray(dsq)[keep], slope[keep], f"{name} d cim_squared")
        # d sqrt(g) = g' / (2 sqrt g); 0 where g == 0 (the defined gradient at x == y).
        with np.errstate(divide="ignore", invalid="ignore"):
            droot_ref = np.where(value > 0, slope / (2 * np.sqrt(value)), 0.0)
        _assert_rel(np.asarray(droot)[keep], droot_ref[keep], f"{name} d cim")


@pytest.mark.parametrize("name", NAMES)
def test_gap_is_kappa0_minus_kappa(name):
    """Away from cancellation the closed form equals kappa(0) - kappa(u), for every sigma."""
    assert set(KERNEL_GAPS) == set(KERNELS)
    u = np.linspace(-4.0, 4.0, 161)
    u = u[~np.isclose(np.abs(u), 1.0)]  # the rectangular step
    for sigma in (0.5, 2.5):
        d = jnp.asarray(u * sigma, jnp.float32)
        got = kernel_gap(name)(d, sigma)
        expected = kernel_at_zero(name) - get_kernel(name)(d, sigma)
        chex.assert_trees_all_close(got, expected, rtol=1e-5, atol=1e-6)
        assert np.all(np.asarray(got) >= 0.0)


def test_kernel_gap_unknown_name():
    with pytest.raises(ValueError) as err:
        kernel_gap("cosine")
    assert "'cosine'" in str(err.value)
    for name in NAMES:
        assert name in str(err.value)


# --------------------------------------------------------------------------- kernel size


def test_silverman_formula_floor_scale():
    values = jnp.asarray(np.random.default_rng(0).normal(size=(40, 3)) * 2.0, jnp.float32)
    n = values.size
    expected = 1.06 * np.std(np.asarray(values)) * n ** (-0.2)
    assert float(silverman_sigma(values, floor=0.0)) == pytest.approx(expected, rel=1e-5)
    assert float(silverman_sigma(values, floor=0.0, scale=3.0)) == pytest.approx(
        3.0 * expected, rel=1e-5
    )
    # Floor: equal values (std 0) and a floor above the estimate.
    assert float(silverman_sigma(jnp.ones((10, 2)), floor=0.25)) == pytest.approx(0.25)
    assert float(silverman_sigma(values, floor=10.0)) == pytest.approx(10.0)


def test_silverman_under_jit_and_without_gradient():
    values = jnp.asarray(np.random.default_rng(1).normal(size=(16, 2)), jnp.float32)
    jitted = jax.jit(lambda v: silverman_sigma(v, floor=0.0))
    assert float(jitted(values)) == pytest.approx(float(silverman_sigma(values, 0.0)), rel=1e-6)
    grad = jax.grad(lambda v: silverman_sigma(v, floor=0.0))(values)
    np.testing.assert_array_equal(np.asarray(grad), 0.0)


def _old_policy(seed, batch, stds=(0.5, 0.8, 1.0)):
    """An old policy's [B, d] mean and std at B states of one distribution."""
    rng = np.random.default_rng(seed)
    d = len(stds)
    mean = 0.05 * rng.normal(size=(batch, d))
    std = np.asarray(stds) * np.exp(0.2 * rng.normal(size=(batch, d)))
    return jnp.asarray(mean, jnp.float32), jnp.asarray(std, jnp.float32)


def test_component_sigma_formula_floor_scale():
    mean, std = _old_policy(0, 40)
    s = np.asarray(std, np.float64).mean(0)
    expected = np.concatenate([s, s / math.sqrt(2.0)])
    got = component_sigma(std, floor=0.0)
    assert got.shape == (6,)
    np.testing.assert_allclose(np.asarray(got), expected, rtol=1e-6)
    np.testing.assert_allclose(
        np.asarray(component_sigma(std, floor=0.0, scale=3.0)), 3.0 * expected, rtol=1e-6
    )
    # The floor acts per component: only the ones below it are raised.
    floored = np.asarray(component_sigma(std, floor=0.5))
    np.testing.assert_allclose(floored, np.maximum(expected, 0.5), rtol=1e-6)
    assert np.any(floored == 0.5) and np.any(floored > 0.5)
    # Through the rule dispatcher, with PenaltyConfig's names.
    assert SIGMA_RULES == ("fixed", "component", "silverman")
    np.testing.assert_allclose(
        np.asarray(kernel_sigma("component", mean, std, scale=2.0, floor=0.0)),
        2.0 * expected,
        rtol=1e-6,
    )
    assert float(kernel_sigma("fixed", mean, std, scale=0.7)) == pytest.approx(0.7)
    values = jnp.concatenate([mean, std], -1)
    assert float(kernel_sigma("silverman", mean, std, scale=2.0, floor=0.05)) == pytest.approx(
        float(silverman_sigma(values, floor=0.05, scale=2.0)), rel=1e-6
    )
    with pytest.raises(ValueError) as err:
        kernel_sigma("mercer", mean, std)
    assert "'mercer'" in str(err.value)
    for rule in SIGMA_RULES:
        assert rule in str(err.value)
    with pytest.raises(ValueError, match="last"):
        component_sigma(jnp.ones(()))


def test_component_sigma_does_not_depend_on_batch_layout_or_size():
    """Same policy, B = 64 vs B = 2048 states: one sigma; the pooled Silverman rule halves."""
    small, large = _old_policy(1, 64), _old_policy(2, 2048)
    sig_small = np.asarray(component_sigma(small[1], floor=0.0))
    sig_large = np.asarray(component_sigma(large[1], floor=0.0))
    # Sampling error of a mean over 64 states: about 2.5% (4 standard errors allowed).
    np.testing.assert_allclose(sig_small, sig_large, rtol=0.1)
    # ... and the right scale: the policy's std (about 0.5, 0.8, 1 times E[exp(0.2 z)]).
    s = np.array([0.5, 0.8, 1.0]) * math.exp(0.02)
    np.testing.assert_allclose(sig_large, np.concatenate([s, s / math.sqrt(2.0)]), rtol=0.02)
    # The layout of the states does not matter at all: [2048, d] vs [32, 64, d], shuffled.
    mean, std = large
    perm = np.random.default_rng(3).permutation(2048)
    regrouped = component_sigma(std[perm].reshape(32, 64, 3), floor=0.0)
    chex.assert_trees_all_close(regrouped, jnp.asarray(sig_large), rtol=1e-5)
    # The old pooled rule measures the layout: 0.2 at B = 64, about 0.1 at B = 2048.
    silver = [float(silverman_sigma(jnp.concatenate(p, -1), floor=0.0)) for p in (small, large)]
    assert silver[0] > 1.6 * silver[1]


def test_component_sigma_under_jit_and_without_gradient():
    _, std = _old_policy(4, 16)
    jitted = jax.jit(lambda s: component_sigma(s, floor=0.0))
    chex.assert_trees_all_close(jitted(std), component_sigma(std, floor=0.0), rtol=1e-6)
    grad = jax.grad(lambda s: jnp.sum(component_sigma(s, floor=0.0)))(std)
    np.testing.assert_array_equal(np.asarray(grad), 0.0)


def test_component_sigma_makes_gaussian_cim_squared_a_scaled_kl():
    """With sigma = [s, s / sqrt 2], gaussian CIM^2 = KL(old || new) / (2d) to second order.

    Steps of 1e-3 std: the float32 CIM^2 (about 1e-7) is only this accurate without
    cancellation; the KL is the float64 closed form.
    """
    rng = np.random.default_rng(5)
    d = 3
    std_row = np.array([0.5, 0.8, 1.0])
    mo = rng.normal(size=(8, d)).astype(np.float32)
    so = np.broadcast_to(std_row, (8, d)).astype(np.float32)  # state-independent std
    mn = (mo + 1e-3 * std_row * rng.normal(size=(8, d))).astype(np.float32)
    sn = (so * np.exp(1e-3 * rng.normal(size=(8, d)))).astype(np.float32)
    sigma = component_sigma(jnp.asarray(so), floor=0.0)
    args = (jnp.asarray(v) for v in (mo, so, mn, sn))
    cim2 = np.asarray(_pcim(*args, "gaussian", sigma, "params", squared=True))
    mo, so, mn, sn = (v.astype(np.float64) for v in (mo, so, mn, sn))
    kl = np.sum(np.log(sn / so) + (so**2 + (mo - mn) ** 2) / (2 * sn**2) - 0.5, axis=-1)
    np.testing.assert_allclose(cim2, kl / (2 * d), rtol=1e-2)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_policy_cim_accepts_component_sigma(estimator):
    mo, so, mn, sn = _policies(6, batch=(5,), d=3)
    key = jax.random.PRNGKey(1)
    sigma = component_sigma(so, floor=0.1)  # [2d]
    per_state = jnp.broadcast_to(sigma, (5, 6))  # [B, 2d]
    kw = dict(kernel="gaussian", estimator=estimator, key=key, num_samples=4)
    got = _pcim(mo, so, mn, sn, sigma=sigma, **kw)
    assert got.shape == (5,)
    chex.assert_trees_all_close(_pcim(mo, so, mn, sn, sigma=per_state, **kw), got, rtol=1e-6)
    if estimator == "params":
        x, y = jnp.concatenate([mo, so], -1), jnp.concatenate([mn, sn], -1)
        expected = _cim(x, y, "gaussian", sigma)
    else:  # the mean half (action scale) per action dimension, repeated over the K samples
        eps = jax.random.normal(key, (4,) + mo.shape)
        x = jnp.moveaxis(mo + so * eps, 0, -2).reshape(5, -1)
        y = jnp.moveaxis(mn + sn * eps, 0, -2).reshape(5, -1)
        expected = _cim(x, y, "gaussian", jnp.tile(sigma[:3], 4))
        by_dim = _pcim(mo, so, mn, sn, sigma=sigma[:3], **kw)
        chex.assert_trees_all_close(by_dim, got, rtol=1e-6)
        with pytest.raises(ValueError, match="sigma's last axis is 5"):
            policy_cim(mo, so, mn, sn, sigma=jnp.ones(5), **kw)
    chex.assert_trees_all_close(got, expected, rtol=1e-5)
    # Differences of different sizes per component change the value: sigma is used per entry.
    assert not np.allclose(np.asarray(got), np.asarray(_pcim(mo, so, mn, sn, sigma=1.0, **kw)))


# --------------------------------------------------------------------------- CIM


@pytest.mark.parametrize("name", NAMES)
def test_cim_matches_definition(name):
    x, y = _pair(0, (6, 5), scale=0.8)
    sigma = 0.7
    u = (np.asarray(x, np.float64) - np.asarray(y, np.float64)) / sigma
    v = REFERENCE[name](u).mean(-1)
    np.testing.assert_allclose(np.asarray(_corr(x, y, name, sigma)), v, rtol=1e-5, atol=1e-6)
    k0 = REFERENCE[name](np.zeros(()))
    expected = np.sqrt(np.maximum(k0 - v, 0.0))
    np.testing.assert_allclose(np.asarray(_cim(x, y, name, sigma)), expected, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(
        np.asarray(_cim_sq(x, y, name, sigma)), expected**2, rtol=1e-4, atol=1e-6
    )


@pytest.mark.parametrize("name", NAMES)
def test_cim_properties_1_and_2(name):
    k0 = KAPPA0[name]
    x, y = _pair(1, (64, 4), scale=1.5)
    c_xy, c_yx = np.asarray(_cim(x, y, name)), np.asarray(_cim(y, x, name))
    assert c_xy.shape == (64,)
    np.testing.assert_allclose(c_xy, c_yx, rtol=0, atol=1e-7)  # Property 2
    assert np.all(c_xy >= 0.0) and np.all(c_xy <= math.sqrt(k0) + 1e-5)  # Property 1
    np.testing.assert_array_equal(np.asarray(_cim(x, x, name)), 0.0)
    # The bound is reached when every difference leaves the support (or the kernel vanishes).
    far = np.asarray(_cim(x, x + 100.0, name))
    np.testing.assert_allclose(far, math.sqrt(kernel_at_zero(name)), rtol=1e-6)
    if name == "gaussian":  # The paper's statement of Property 1: 0 <= CIM < 1.
        assert np.all(c_xy < 1.0)


@pytest.mark.parametrize("name", NAMES)
def test_cim_gradient_finite_at_and_near_equality(name):
    x, _ = _pair(2, (3, 4))
    grad_fn = fast_jit(jax.grad(lambda a, b, s: jnp.sum(cim(a, b, name, s)), argnums=(0, 1, 2)))
    for offset in (0.0, 1e-6, 1e-4, 1e-3, 1e-2):
        y = x + offset * jnp.linspace(-1.0, 1.0, x.size).reshape(x.shape)
        grads = grad_fn(x, y, 1.0)
        for g in grads:
            assert np.all(np.isfinite(np.asarray(g))), (name, offset)
    # At x == y the gradient is defined as 0 (the value is exact: 0).
    for g in grad_fn(x, x, 1.0):
        np.testing.assert_array_equal(np.asarray(g), 0.0)


def test_naive_sqrt_would_give_nan_gradient():
    """Why cim uses a safe sqrt: sqrt'(0) = inf, times a zero kernel slope, is NaN."""
    x = jnp.ones((2, 3))
    naive = fast_jit(jax.grad(lambda a: jnp.sum(jnp.sqrt(cim_squared(a, x, "gaussian")))))(x)
    assert not np.all(np.isfinite(np.asarray(naive)))
    safe = fast_jit(jax.grad(lambda a: jnp.sum(cim(a, x, "gaussian"))))(x)
    assert np.all(np.isfinite(np.asarray(safe)))


def test_cim_array_sigma_broadcasts():
    x, y = _pair(3, (4, 3))
    scalar = np.asarray(_cim(x, y, "gaussian", 1.3))
    per_element = np.asarray(_cim(x, y, "gaussian", jnp.full((3,), 1.3)))
    per_row = np.asarray(_cim(x, y, "gaussian", jnp.full((4, 1), 1.3)))
    assert per_element.shape == per_row.shape == (4,)
    np.testing.assert_allclose(per_element, scalar, rtol=1e-6)
    np.testing.assert_allclose(per_row, scalar, rtol=1e-6)
    sig = np.array([0.5, 1.0, 2.0])
    u = (np.asarray(x, np.float64) - np.asarray(y, np.float64)) / sig
    expected = np.sqrt(1.0 - np.exp(-(u**2) / 2).mean(-1))
    np.testing.assert_allclose(
        np.asarray(_cim(x, y, "gaussian", jnp.asarray(sig))), expected, rtol=1e-5
    )


def test_rectangular_cim_has_zero_gradient_almost_everywhere():
    x, y = _pair(4, (5, 4))
    g = fast_jit(jax.grad(lambda a: jnp.sum(cim(a, y, "rectangular"))))(x)
    np.testing.assert_array_equal(np.asarray(g), 0.0)


# --------------------------------------------------------------------------- Property 3


def _triangle_candidates(seed):
    """Random and structured triples (x, y, z), grouped by vector length N."""
    rng = np.random.default_rng(seed)
    groups = []
    for n in (1, 2, 4):
        for scale in (0.3, 0.8, 1.5, 4.0):
            x, y, z = (rng.normal(size=(1500, n)) * scale for _ in range(3))
            groups.append((x, y, z))
        # Perturbations of collinear triples: y near the segment [x, z].
        x = rng.normal(size=(1500, n)) * 2.0
        z = rng.normal(size=(1500, n)) * 2.0
        t = rng.uniform(size=(1500, 1))
        y = x + t * (z - x) + 0.05 * rng.normal(size=(1500, n))
        groups.append((x, y, z))
    # Structured 1-D grid: x = 0, y = a, z = a + b, a and b across every support edge.
    a, b = np.meshgrid(np.linspace(0.0, 3.0, 61), np.linspace(0.0, 3.0, 61))
    a, b = a.reshape(-1, 1), b.reshape(-1, 1)
    groups.append((np.zeros_like(a), a, a + b))
    # Same in 2-D, the second coordinate spread by an independent grid.
    c = np.repeat(np.linspace(-1.0, 1.0, 5), a.shape[0])[:, None]
    a2, b2 = np.tile(a, (5, 1)), np.tile(b, (5, 1))
    groups.append((np.hstack([0 * a2, c]), np.hstack([a2, 0 * c]), np.hstack([a2 + b2, -c])))
    return groups


@functools.partial(fast_jit, static_argnames="kernel")
def _triangle_sides(x, y, z, kernel, sigma):
    return cim(x, z, kernel, sigma), cim(x, y, kernel, sigma) + cim(y, z, kernel, sigma)


def _search_violations(name, sigma, seed, tol=1e-5):
    """Counts triples with CIM(x,z) > CIM(x,y) + CIM(y,z) + tol.

    Evaluated in float64 (a local x64 context), so that rounding stays far below the
    tolerance on every side of the inequality.
    """
    total, count, max_ratio = 0, 0, 0.0
    worst_margin, worst = -np.inf, None
    for x, y, z in _triangle_candidates(seed):
        with jax.enable_x64(True):
            x, y, z = (jnp.asarray(v, jnp.float64) for v in (x, y, z))
            lhs, rhs = (np.asarray(v) for v in _triangle_sides(x, y, z, name, sigma))
        margin = lhs - rhs
        total += margin.size
        count += int(np.sum(margin > tol))
        ratio = np.max(lhs[rhs > 0] / rhs[rhs > 0], initial=0.0)
        max_ratio = max(max_ratio, float(ratio))
        # x = y = z (margin 0) is no evidence either way: look at the others for the worst.
        margin = np.where((lhs == 0) & (rhs == 0), -np.inf, margin)
        i = int(np.argmax(margin))
        if margin[i] > worst_margin:
            worst_margin = float(margin[i])
            worst = tuple(np.asarray(v[i]).round(4).tolist() for v in (x, y, z))
            worst += (float(lhs[i]), float(rhs[i]), max_ratio)
    return total, count, worst_margin, worst[:-1] + (max_ratio,)


def _report(name, sigma, total, count, margin, worst):
    x, y, z, lhs, rhs, max_ratio = worst
    msg = (
        f"CIM triangle inequality, kernel={name}, sigma={sigma}: {count} violations in "
        f"{total} triples (tol 1e-5); worst margin CIM(x,z) - CIM(x,y) - CIM(y,z) = "
        f"{margin:.3g} at x={x}, y={y}, z={z} (CIM(x,z)={lhs:.4g}, sum={rhs:.4g}); "
        f"max CIM(x,z) / (CIM(x,y) + CIM(y,z)) = {max_ratio:.6g}"
    )
    print(msg)
    warnings.warn(msg, UserWarning, stacklevel=2)


N_TRIPLES = 3 * 5 * 1500 + 61 * 61 + 5 * 61 * 61


@pytest.mark.parametrize("name", list(POSITIVE_DEFINITE_KERNELS))
@pytest.mark.parametrize("sigma", [0.5, 1.0])
def test_triangle_inequality_positive_definite(name, sigma):
    total, count, margin, worst = _search_violations(name, sigma, seed=10)
    assert total == N_TRIPLES
    assert count == 0, (name, sigma, margin, worst)


@pytest.mark.parametrize("name", NON_PD_KERNELS)
@pytest.mark.parametrize("sigma", [0.5, 1.0])
def test_triangle_inequality_search_non_positive_definite(name, sigma):
    """Property 3 claims the inequality "for any kernel"; the proof needs a PD kernel.

    Findings (recorded in docs/PAPER.md): the rectangular CIM violates it (it is 0 for any
    two points closer than sigma); Epanechnikov and biweight do not, although their kernels
    are not positive definite (see the two tests below for why).
    """
    total, count, margin, worst = _search_violations(name, sigma, seed=11)
    _report(name, sigma, total, count, margin, worst)
    assert total == N_TRIPLES
    if name == "rectangular":
        assert count > 0
        assert margin > 0.5
    else:
        assert count == 0, (name, sigma, margin, worst)


def test_rectangular_triangle_counterexample():
    x, y, z = jnp.asarray([[0.0]]), jnp.asarray([[0.6]]), jnp.asarray([[1.2]])
    d_xy = float(_cim(x, y, "rectangular")[0])
    d_yz = float(_cim(y, z, "rectangular")[0])
    d_xz = float(_cim(x, z, "rectangular")[0])
    assert d_xy == 0.0 and d_yz == 0.0  # not even a metric: 0 for x != y
    assert d_xz == pytest.approx(math.sqrt(0.5))
    assert d_xz > d_xy + d_yz


@pytest.mark.parametrize("name", NON_PD_KERNELS)
def test_non_pd_kernels_are_not_positive_definite(name):
    """Appendix B's proof (a feature map with <Phi(x), Phi(y)> = kappa(x - y)) needs PD."""
    pts = np.arange(0.0, 8.0, 0.1)
    gram = np.asarray(get_kernel(name)(jnp.asarray(pts[:, None] - pts[None, :]), 1.0), np.float64)
    assert np.linalg.eigvalsh(gram).min() < -0.1


@pytest.mark.parametrize("name", NAMES)
def test_one_dimensional_cim_profile(name):
    """CIM is an l2 combination of the per-element profile f(t) = sqrt(kappa(0) - kappa(t)).

    If f is non-decreasing and concave on t >= 0 with f(0) = 0 it is subadditive, each
    coordinate's f(|x_i - y_i|) is a metric, and so is their root-mean-square: the
    triangle inequality then holds whether or not the kernel is positive definite. This is
    the case for every kernel here but the rectangular one, whose profile is a step.
    """
    t = np.linspace(0.0, 4.0, 401)
    f = np.sqrt(np.maximum(REFERENCE[name](0.0) - REFERENCE[name](t), 0.0))
    monotone = np.all(np.diff(f) >= -1e-12)
    concave = np.all(np.diff(f, 2) <= 1e-9)
    if name == "rectangular":
        assert monotone and not concave
    else:
        assert monotone and concave, name


# --------------------------------------------------------------------------- policy_cim


def _policies(seed, batch=(5,), d=3):
    rng = np.random.default_rng(seed)
    normal = lambda: rng.normal(size=batch + (d,))
    mean_old = normal()
    std_old = np.exp(0.3 * normal())
    mean_new = mean_old + 0.3 * normal()
    std_new = std_old * np.exp(0.2 * normal())
    return tuple(jnp.asarray(v, jnp.float32) for v in (mean_old, std_old, mean_new, std_new))


@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("batch", [(5,), (2, 3)])
def test_policy_cim_shapes_and_squared(estimator, batch):
    mo, so, mn, sn = _policies(0, batch)
    key = jax.random.PRNGKey(7)

    @fast_jit
    def run(mo, so, mn, sn, key):
        kw = dict(kernel="biweight", sigma=1.2, estimator=estimator, key=key, num_samples=4)
        c = policy_cim(mo, so, mn, sn, **kw)
        c2 = policy_cim(mo, so, mn, sn, squared=True, **kw)
        return c, c2, policy_cim(mo, so, mo, so, **kw)

    c, c2, same = (np.asarray(v) for v in run(mo, so, mn, sn, key))
    assert c.shape == c2.shape == same.shape == batch
    assert np.all(c > 0.0)
    np.testing.assert_allclose(c2, c**2, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(same, 0.0)


def test_policy_cim_params_estimator_is_cim_of_concatenation():
    mo, so, mn, sn = _policies(1)
    got = _pcim(mo, so, mn, sn, kernel="triangular", sigma=0.8, estimator="params")
    x, y = jnp.concatenate([mo, so], -1), jnp.concatenate([mn, sn], -1)
    np.testing.assert_allclose(np.asarray(got), np.asarray(_cim(x, y, "triangular", 0.8)))
    sym = _pcim(mn, sn, mo, so, kernel="triangular", sigma=0.8, estimator="params")
    np.testing.assert_allclose(np.asarray(got), np.asarray(sym), atol=1e-7)


def test_policy_cim_samples_estimator():
    mo, so, mn, sn = _policies(2)
    key = jax.random.PRNGKey(3)
    got = _pcim(mo, so, mn, sn, estimator="samples", key=key, num_samples=6)
    # Paired reparameterised samples with shared noise, flattened to K * d per state.
    eps = jax.random.normal(key, (6,) + mo.shape)
    x = jnp.moveaxis(mo + so * eps, 0, -2).reshape(mo.shape[0], -1)
    y = jnp.moveaxis(mn + sn * eps, 0, -2).reshape(mo.shape[0], -1)
    np.testing.assert_allclose(np.asarray(got), np.asarray(_cim(x, y)), rtol=1e-5)
    # Symmetric in the two policies (same noise), zero for identical ones.
    sym = _pcim(mn, sn, mo, so, estimator="samples", key=key, num_samples=6)
    np.testing.assert_allclose(np.asarray(got), np.asarray(sym), atol=1e-6)
    np.testing.assert_array_equal(
        np.asarray(_pcim(mo, so, mo, so, estimator="samples", key=key)), 0.0
    )
    # Different policies give a positive CIM.
    assert np.all(np.asarray(got) > 0.0)


def test_policy_cim_errors():
    mo, so, mn, sn = _policies(3)
    with pytest.raises(ValueError, match="key"):
        policy_cim(mo, so, mn, sn, estimator="samples")
    with pytest.raises(ValueError) as err:
        policy_cim(mo, so, mn, sn, estimator="monte-carlo")
    assert "'monte-carlo'" in str(err.value)
    for e in ESTIMATORS:
        assert e in str(err.value)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_policy_cim_gradient_finite_at_equal_policies(estimator):
    mo, so, _, _ = _policies(4)
    key = jax.random.PRNGKey(0)

    @fast_jit
    def grads(mean, std):  # every kernel in one compilation
        out = {}
        for kernel in NAMES:
            for squared in (False, True):

                def f(m, s, kernel=kernel, squared=squared):
                    c = policy_cim(mo, so, m, s, kernel, 1.0, estimator, key, squared=squared)
                    return jnp.sum(c)

                out[kernel, squared] = jax.grad(f, argnums=(0, 1))(mean, std)
        return out

    for (kernel, squared), (gm, gs) in grads(mo, so).items():
        # Finite, and 0: the CIM is minimal at equal policies (safe sqrt, |.|' (0) = 0).
        np.testing.assert_array_equal(np.asarray(gm), 0.0, err_msg=f"{kernel} {squared}")
        np.testing.assert_array_equal(np.asarray(gs), 0.0, err_msg=f"{kernel} {squared}")


# --------------------------------------------------------------------------- shape checks


def test_cim_rejects_mismatched_shapes_at_trace_time():
    x = jnp.zeros((4, 3))
    for fn in (cim, cim_squared, correntropy):
        with pytest.raises(AssertionError, match="same shape"):
            fn(x, jnp.zeros((4, 2)))
        with pytest.raises(AssertionError, match="same shape"):  # no silent broadcasting
            fn(x, jnp.zeros((3,)))
        with pytest.raises(AssertionError, match="N >= 1"):
            fn(jnp.zeros(()), jnp.zeros(()))
        with pytest.raises(AssertionError, match="sigma must broadcast"):
            fn(x, x, "gaussian", jnp.ones((2,)))
    # Under jit the checks run while tracing, on shapes only.
    with pytest.raises(AssertionError, match="same shape"):
        jax.jit(cim)(x, jnp.zeros((4, 2)))


def test_policy_cim_rejects_mismatched_shapes():
    mo, so, mn, sn = _policies(7, batch=(5,), d=3)
    with pytest.raises(AssertionError, match="share one shape"):
        policy_cim(mo, so, mn[:, :2], sn[:, :2])
    with pytest.raises(AssertionError, match="share one shape"):
        policy_cim(mo, so[0], mn, sn)  # a [d] std would broadcast silently
    with pytest.raises(AssertionError, match="sigma must broadcast"):
        policy_cim(mo, so, mn, sn, sigma=jnp.ones(3))  # [d] is not the [mean, std] layout


def test_objectives_reject_mismatched_shapes():
    from cimppo_jax import cim_objective, clip_objective, kl_objective

    r, a = jnp.ones(8), jnp.ones(8)
    with pytest.raises(AssertionError, match="same shape"):
        clip_objective(r, a[:, None], 0.2)  # [B] against [B, 1]: would broadcast to [B, B]
    with pytest.raises(AssertionError, match="same shape"):
        kl_objective(r, a, jnp.ones(4), 0.5)
    with pytest.raises(AssertionError, match="same shape"):
        cim_objective(r, a, jnp.ones((8, 1)), 1.0)
    with pytest.raises(AssertionError, match="alpha must be a scalar"):
        cim_objective(r, a, jnp.ones(8), jnp.ones(8))
    with pytest.raises(AssertionError, match="floats"):
        clip_objective(r, jnp.ones(8, jnp.int32), 0.2)
    # The right shapes pass, under jit too.
    assert float(jax.jit(cim_objective)(r, a, jnp.zeros(8), 1.0)) == pytest.approx(1.0)
