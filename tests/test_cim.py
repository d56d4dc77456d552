"""The CIM (eq. 33-36), its Properties 1-3, policy_cim and its shape checks."""

import functools
import math
import warnings

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from kernel_refs import (
    KAPPA0,
    NAMES,
    NON_PD_KERNELS,
    REFERENCE,
    _cim,
    _cim_sq,
    _corr,
    _pcim,
    fast_jit,
)
from kernel_refs import pair as _pair

from cimppo_jax import (
    ESTIMATORS,
    POSITIVE_DEFINITE_KERNELS,
    cim,
    cim_squared,
    correntropy,
    get_kernel,
    kernel_at_zero,
    policy_cim,
)
from cimppo_jax.divergences.kernels import component_sigma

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
                    c = policy_cim(
                        mo, so, m, s, kernel, 1.0, estimator=estimator, key=key, squared=squared
                    )
                    return jnp.sum(c)

                out[kernel, squared] = jax.grad(f, argnums=(0, 1))(mean, std)
        return out

    for (kernel, squared), (gm, gs) in grads(mo, so).items():
        # Finite, and 0: the CIM is minimal at equal policies (safe sqrt, |.|' (0) = 0).
        np.testing.assert_array_equal(np.asarray(gm), 0.0, err_msg=f"{kernel} {squared}")
        np.testing.assert_array_equal(np.asarray(gs), 0.0, err_msg=f"{kernel} {squared}")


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
