"""Table I kernels, their gaps and the kernel-size rules (eq. 33-36 of the paper's CIM)."""

import decimal
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from kernel_refs import (
    KAPPA0,
    NAMES,
    REFERENCE,
    SUPPORT,
    _pcim,
    fast_jit,
)

from cimppo_jax import (
    KERNELS,
    cim,
    cim_squared,
    get_kernel,
    kernel_at_zero,
    silverman_sigma,
)
from cimppo_jax.divergences.kernels import (
    KERNEL_GAPS,
    SIGMA_RULES,
    component_sigma,
    kernel_gap,
    kernel_sigma,
)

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
    cim2 = np.asarray(_pcim(*args, "gaussian", sigma, estimator="params", squared=True))
    mo, so, mn, sn = (v.astype(np.float64) for v in (mo, so, mn, sn))
    kl = np.sum(np.log(sn / so) + (so**2 + (mo - mn) ** 2) / (2 * sn**2) - 0.5, axis=-1)
    np.testing.assert_allclose(cim2, kl / (2 * d), rtol=1e-2)
