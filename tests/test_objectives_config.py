"""Surrogates (eq. 24-26, Section IV.B), Algorithm 1's beta rule, PenaltyConfig, policy_loss."""

import functools
import math

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from kernel_refs import fast_jit  # tiny programs: XLA CPU optimisation turned down

from cimppo_jax import (
    ESTIMATORS,
    KERNELS,
    PENALTIES,
    SIGMA_RULES,
    PenaltyConfig,
    adapt_kl_beta,
    cim_objective,
    clip_objective,
    gaussian_entropy,
    gaussian_kl,
    kernel_size,
    kl_objective,
    policy_cim,
    policy_loss,
    silverman_sigma,
    value_loss,
)
from cimppo_jax.penalties import PAPER_PENALTIES, get_penalty

KERNEL_NAMES = sorted(KERNELS)

DIAGNOSTIC_KEYS = {
    "approx_kl",
    "clip_fraction",
    "kl",
    "cim",
    "sigma",
    "beta",
    "kl_asymmetry",
    "theorem1_term",
}

# --------------------------------------------------------------------------- objectives


def test_clip_objective_by_hand():
    ratio = jnp.asarray([0.5, 0.9, 1.0, 1.1, 1.5, 1.5, 0.5])
    adv = jnp.asarray([1.0, 1.0, 2.0, -1.0, 1.0, -1.0, -1.0])
    # eps = 0.2: min(r A, clip(r) A) per sample
    #   0.5 * 1 vs 0.8 * 1 -> 0.5;  0.9 vs 0.9 -> 0.9;  2 vs 2 -> 2;  -1.1 vs -1.1 -> -1.1
    #   1.5 vs 1.2 -> 1.2;  -1.5 vs -1.2 -> -1.5;  -0.5 vs -0.8 -> -0.8
    expected = np.mean([0.5, 0.9, 2.0, -1.1, 1.2, -1.5, -0.8])
    assert float(clip_objective(ratio, adv, 0.2)) == pytest.approx(expected, rel=1e-6)


def test_kl_and_cim_objectives_by_hand():
    ratio = jnp.asarray([1.0, 1.2, 0.8])
    adv = jnp.asarray([1.0, -2.0, 0.5])
    penalty = jnp.asarray([0.1, 0.3, 0.2])
    # mean(r A) = (1 - 2.4 + 0.4) / 3 = -1/3; mean(penalty) = 0.2
    assert float(kl_objective(ratio, adv, penalty, 0.5)) == pytest.approx(-1 / 3 - 0.1, rel=1e-6)
    assert float(cim_objective(ratio, adv, penalty, 2.0)) == pytest.approx(-1 / 3 - 0.4, rel=1e-6)
    assert float(cim_objective(ratio, adv, penalty, 0.0)) == pytest.approx(-1 / 3, rel=1e-6)


@pytest.mark.parametrize(
    "kl,beta,expected",
    [
        (0.01, 0.5, 0.25),  # d < d_targ / 1.5 = 0.0667: halve
        (0.2, 0.5, 1.0),  # d > 1.5 d_targ = 0.15: double
        (0.1, 0.5, 0.5),  # in between: keep
        (0.1 / 1.5, 0.5, 0.5),  # the bounds themselves keep (strict inequalities)
        (0.15, 0.5, 0.5),
        (0.01, 1.5e-4, 1e-4),  # halving clipped at beta_min
        (0.2, 8.0, 10.0),  # doubling clipped at beta_max
    ],
)
def test_adapt_kl_beta_branches(kl, beta, expected):
    got = float(adapt_kl_beta(jnp.asarray(beta), jnp.asarray(kl), 0.1))
    assert got == pytest.approx(expected, rel=1e-5)


def test_adapt_kl_beta_custom_bounds_and_jit():
    f = jax.jit(adapt_kl_beta, static_argnames=("beta_min", "beta_max"))
    assert float(f(1.0, 1.0, 0.1, beta_min=0.5, beta_max=1.5)) == pytest.approx(1.5)
    assert float(f(1.0, 0.0, 0.1, beta_min=0.75, beta_max=1.5)) == pytest.approx(0.75)
    betas = jax.vmap(lambda k: adapt_kl_beta(0.5, k, 0.1))(jnp.asarray([0.0, 0.1, 1.0]))
    np.testing.assert_allclose(np.asarray(betas), [0.25, 0.5, 1.0], rtol=1e-6)


# --------------------------------------------------------------------------- PenaltyConfig


def test_penalty_config_defaults_are_table_iii():
    c = PenaltyConfig()
    names = (c.penalty, c.kernel, c.sigma_rule, c.estimator)
    assert names == ("cim", "gaussian", "fixed", "params")
    assert (c.alpha, c.sigma, c.epsilon, c.d_targ, c.init_beta) == (1.0, 1.0, 0.2, 0.1, 0.5)
    assert (c.beta_min, c.beta_max) == (1e-4, 10.0)
    assert (c.alpha_min, c.alpha_max, c.cim_target) == (1e-3, 1e4, 1e-3)  # cim_adaptive's
    # Static fields are aux data, numbers are leaves (the last: the switched penalty's
    # member index, 0 for a single penalty).
    assert jax.tree_util.tree_leaves(c) == [1.0, 1.0, 0.1, 0.2, 0.1, 0.5, 1e-3, 0.0]


@pytest.mark.parametrize(
    "field,bad,choices",
    [
        ("penalty", "ppo", PENALTIES),
        ("kernel", "cosine", tuple(KERNELS)),
        ("sigma_rule", "mercer", SIGMA_RULES),
        ("estimator", "monte-carlo", ESTIMATORS),
        ("kernel", 3, tuple(KERNELS)),
    ],
)
def test_penalty_config_bad_names(field, bad, choices):
    with pytest.raises(ValueError) as err:
        PenaltyConfig(**{field: bad})
    msg = str(err.value)
    assert field in msg and repr(bad) in msg
    for choice in choices:
        assert choice in msg


@pytest.mark.parametrize(
    "kwargs,shown",
    [
        (dict(alpha=-0.5), "-0.5"),
        (dict(alpha=float("nan")), "nan"),
        (dict(sigma=0.0), "0.0"),
        (dict(sigma=-1.0), "-1.0"),
        (dict(sigma_floor=0.0), "0.0"),
        (dict(epsilon=1.0), "1.0"),
        (dict(epsilon=1.5), "1.5"),
        (dict(epsilon=0.0), "0.0"),
        (dict(d_targ=0.0), "0.0"),
        (dict(d_targ=-0.1), "-0.1"),
        (dict(init_beta=0.0), "0.0"),
        (dict(init_beta=-2.0), "-2.0"),
        (dict(beta_min=0.0), "beta_min=0.0"),
        (dict(beta_min=2.0, beta_max=1.0), "beta_max=1.0"),
        (dict(alpha=np.asarray([1.0, -1.0])), "-1."),
        (dict(num_samples=0), "0"),
        (dict(squared="yes"), "'yes'"),
    ],
)
def test_penalty_config_bad_numbers(kwargs, shown):
    with pytest.raises(ValueError) as err:
        PenaltyConfig(**kwargs)
    msg = str(err.value)
    assert shown in msg
    assert next(iter(kwargs)) in msg


def test_penalty_config_accepts_edge_values_and_arrays():
    PenaltyConfig(alpha=0.0, epsilon=0.999, beta_min=1.0, beta_max=1.0)
    c = PenaltyConfig(alpha=np.asarray([0.0, 1.0]), sigma=jnp.asarray([0.5, 2.0]))
    assert c.alpha.shape == (2,)


def test_penalty_config_vmap_axes():
    c = PenaltyConfig(penalty="kl", kernel="laplace", alpha=jnp.ones(3))
    axes = c.vmap_axes(alpha=0, sigma=0, epsilon=0)
    assert isinstance(axes, PenaltyConfig)
    assert (axes.penalty, axes.kernel) == ("kl", "laplace")
    assert (axes.alpha, axes.sigma, axes.epsilon, axes.d_targ) == (0, 0, 0, None)
    with pytest.raises(ValueError, match="kernel"):
        c.vmap_axes(kernel=0)


# --------------------------------------------------------------------------- policy_loss


def _log_prob(a, mean, std):
    return jnp.sum(-0.5 * ((a - mean) / std) ** 2 - jnp.log(std) - 0.5 * math.log(2 * math.pi), -1)


def _surrogate(params, config, batch, key):
    """policy_loss as a function of the new policy's (mean, log_std), actions fixed."""
    mean, log_std = params
    a, adv, mean_old, log_std_old = batch
    # Both std's computed the same way, so new == old holds bit for bit at log_std_old.
    std, std_old = jnp.exp(log_std), jnp.exp(log_std_old)
    return policy_loss(
        config,
        _log_prob(a, mean, std),
        _log_prob(a, mean_old, std_old),
        adv,
        mean_old,
        std_old,
        mean,
        std,
        key=key,
    )


def _batch(seed, b=8, d=2, log_std=False):
    """(actions, advantages, old mean, old std or log-std) of a small Gaussian batch."""
    rng = np.random.default_rng(seed)  # NumPy: jax.random would compile for every shape
    mean_old = rng.normal(size=(b, d)).astype(np.float32)
    log_std_old = (0.3 * rng.normal(size=(b, d))).astype(np.float32)
    std_old = np.exp(log_std_old)
    a = mean_old + std_old * rng.normal(size=(b, d)).astype(np.float32)
    adv = rng.normal(size=(b,)).astype(np.float32)
    out = (a, adv, mean_old, log_std_old if log_std else std_old)
    return tuple(jnp.asarray(v, jnp.float32) for v in out)


@functools.cache
def _matrix_results(penalty, estimator):
    """Every kernel of one (penalty, estimator) in one compilation (keeps the suite fast).

    Per kernel: jit(grad) of the loss at new == old, and jit(vmap) of the loss over a batch
    of 3 inputs whose first element is the new == old case.
    """
    batch = _batch(0, log_std=True)
    params = (batch[2], batch[3])
    key = jax.random.PRNGKey(1)
    bbatch = jax.tree_util.tree_map(lambda x: jnp.stack([x, x, 1.5 * x]), batch)
    bparams = jax.tree_util.tree_map(lambda x: jnp.stack([x, x + 0.1, x - 0.3]), params)
    bkeys = jnp.stack([key, jax.random.PRNGKey(2), jax.random.PRNGKey(3)])
    configs = {k: PenaltyConfig(penalty=penalty, kernel=k, estimator=estimator) for k in KERNELS}

    @fast_jit
    def run(configs, params, batch, key, bparams, bbatch, bkeys):
        out = {}
        for name, cfg in configs.items():
            grads, diag = jax.grad(_surrogate, has_aux=True)(params, cfg, batch, key)
            loss, _ = _surrogate(params, cfg, batch, key)
            vmapped = jax.vmap(_surrogate, in_axes=(0, None, 0, 0))
            bloss, bdiag = vmapped(bparams, cfg, bbatch, bkeys)
            out[name] = dict(grads=grads, diag=diag, loss=loss, bloss=bloss, bdiag=bdiag)
        return out

    out = run(configs, params, batch, key, bparams, bbatch, bkeys)
    return jax.tree_util.tree_map(np.asarray, out), batch


def _vanilla_pg_grads(batch):
    """Gradient of -mean(r A) at r = 1, analytic, w.r.t. (mean, log_std) of a Gaussian."""
    a, adv, mean, log_std = (np.asarray(v, np.float64) for v in batch)
    std = np.exp(log_std)
    z = (a - mean) / std
    w = -adv[:, None] / adv.shape[0]
    return w * z / std, w * (z**2 - 1.0)


@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("penalty", PENALTIES)
def test_policy_loss_grad_and_vmap(penalty, kernel, estimator):
    results, batch = _matrix_results(penalty, estimator)
    r = results[kernel]
    g_mean, g_log_std = r["grads"]
    assert np.all(np.isfinite(g_mean)) and np.all(np.isfinite(g_log_std))
    # At new == old the clip is inactive, KL is at its minimum and the CIM's gradient is 0,
    # so every surrogate has the plain policy gradient of E[r A].
    ref_mean, ref_log_std = _vanilla_pg_grads(batch)
    np.testing.assert_allclose(g_mean, ref_mean, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(g_log_std, ref_log_std, rtol=1e-4, atol=1e-6)
    # At new == old the ratio is 1, so the loss is -mean(A).
    assert float(r["loss"]) == pytest.approx(-float(np.mean(batch[1])), rel=1e-5, abs=1e-6)
    # vmap over a batch of inputs: shapes, finite values, element 0 is the unbatched case.
    assert r["bloss"].shape == (3,)
    assert np.all(np.isfinite(r["bloss"]))
    assert r["bloss"][0] == pytest.approx(float(r["loss"]), rel=1e-5, abs=1e-6)
    assert set(r["bdiag"]) == DIAGNOSTIC_KEYS
    assert all(v.shape == (3,) for v in r["bdiag"].values())
    assert np.all(r["bdiag"]["kl"][1:] > 0.0) and np.all(r["bdiag"]["cim"][1:] >= 0.0)


@pytest.mark.parametrize("penalty", PENALTIES)
def test_policy_loss_diagnostics_at_equal_policies(penalty):
    results, batch = _matrix_results(penalty, "params")
    d = batch[2].shape[-1]
    for kernel, r in results.items():
        diag = r["diag"]
        assert set(diag) == DIAGNOSTIC_KEYS, kernel
        assert all(np.ndim(v) == 0 for v in diag.values())
        assert abs(float(diag["approx_kl"])) < 1e-6
        assert float(diag["clip_fraction"]) == 0.0
        assert abs(float(diag["kl"])) < 1e-6
        assert float(diag["cim"]) == 0.0
        assert abs(float(diag["kl_asymmetry"])) < 1e-6
        assert abs(float(diag["theorem1_term"])) < 1e-6
        assert float(diag["sigma"]) == pytest.approx(1.0)
        # The carried coefficient's start: init_beta (0.5), the adaptive CIM's 2 d init_beta.
        start = get_penalty(penalty).initial_coef(PenaltyConfig(penalty=penalty), d)
        assert float(diag["beta"]) == pytest.approx(start)


_policy_loss = fast_jit(policy_loss)


@pytest.mark.parametrize("penalty", PAPER_PENALTIES)
def test_policy_loss_values_away_from_equality(penalty):
    a, adv, mo, so = _batch(3)
    mn, sn = mo + 0.2, so * 1.3
    lp_new, lp_old = _log_prob(a, mn, sn), _log_prob(a, mo, so)
    config = PenaltyConfig(penalty=penalty, kernel="triangular", alpha=2.0, epsilon=0.1)
    loss, diag = _policy_loss(config, lp_new, lp_old, adv, mo, so, mn, sn, beta=0.7)

    @fast_jit
    def by_hand(lp_new, lp_old, adv, mo, so, mn, sn):
        ratio = jnp.exp(lp_new - lp_old)
        kl = gaussian_kl(mo, so, mn, sn)
        cim_values = policy_cim(mo, so, mn, sn, "triangular", 1.0)
        expected = {
            "clip": -clip_objective(ratio, adv, 0.1),
            "kl": -(jnp.mean(ratio * adv) - 0.7 * jnp.mean(kl)),
            "cim": -(jnp.mean(ratio * adv) - 2.0 * jnp.mean(cim_values)),
        }[penalty]
        return expected, ratio, kl, cim_values

    expected, ratio, kl, cim_values = by_hand(lp_new, lp_old, adv, mo, so, mn, sn)
    assert float(loss) == pytest.approx(float(expected), rel=1e-5, abs=1e-6)
    assert float(diag["beta"]) == pytest.approx(0.7)
    assert float(diag["kl"]) == pytest.approx(float(jnp.mean(kl)), rel=1e-5)
    assert float(diag["cim"]) == pytest.approx(float(jnp.mean(cim_values)), rel=1e-5)
    r = np.asarray(ratio)
    assert float(diag["clip_fraction"]) == pytest.approx(np.mean(np.abs(r - 1) > 0.1))
    approx_kl = np.mean((r - 1) - np.log(r))
    assert float(diag["approx_kl"]) == pytest.approx(approx_kl, rel=1e-4)


def test_policy_loss_treats_old_policy_as_constant():
    batch = _batch(4)
    a, adv, mo, so = batch
    config = PenaltyConfig(penalty="kl")

    def f(mean_old, std_old, lp_old):
        mn, sn = mo + 0.1, so
        return policy_loss(config, _log_prob(a, mn, sn), lp_old, adv, mean_old, std_old, mn, sn)[0]

    grads = fast_jit(jax.grad(f, argnums=(0, 1, 2)))(mo, so, _log_prob(a, mo, so))
    for g in grads:
        np.testing.assert_array_equal(np.asarray(g), 0.0)


def test_policy_loss_samples_key_handling():
    a, adv, mo, so = _batch(5)
    lp = _log_prob(a, mo, so)
    with pytest.raises(ValueError, match="key"):
        policy_loss(PenaltyConfig(penalty="cim", estimator="samples"), lp, lp, adv, mo, so, mo, so)
    # For clip and KL the CIM is only a diagnostic: a default key is used.
    loss, diag = _policy_loss(
        PenaltyConfig(penalty="clip", estimator="samples"), lp, lp, adv, mo, so, mo + 0.1, so
    )
    assert np.isfinite(float(loss)) and float(diag["cim"]) > 0.0


def test_kernel_size_rules():
    _, _, mo, so = _batch(6)
    fixed = PenaltyConfig(sigma=0.7)
    assert float(kernel_size(fixed, mo, so)) == pytest.approx(0.7)
    silver = PenaltyConfig(sigma_rule="silverman", sigma=2.0, sigma_floor=0.05)
    expected = silverman_sigma(jnp.concatenate([mo, so], -1), floor=0.05, scale=2.0)
    assert float(kernel_size(silver, mo, so)) == pytest.approx(float(expected), rel=1e-6)
    floored = PenaltyConfig(sigma_rule="silverman", sigma_floor=0.5)
    assert float(kernel_size(floored, jnp.zeros((4, 2)), jnp.ones((4, 2)))) == pytest.approx(0.5)


@pytest.mark.parametrize(
    "penalty,estimator,sigma_rule",
    [
        ("clip", "params", "fixed"),
        ("kl", "params", "fixed"),
        ("cim", "params", "fixed"),
        ("cim", "samples", "fixed"),
        ("cim", "params", "silverman"),
    ],
)
def test_policy_loss_vmap_over_config(penalty, estimator, sigma_rule):
    """A sweep: vmap over a PenaltyConfig whose alpha / sigma / epsilon are arrays."""
    a, adv, mo, so = _batch(7)
    mn, sn = mo + 0.3 * jnp.sin(a), so * 1.2
    lp_new, lp_old = _log_prob(a, mn, sn), _log_prob(a, mo, so)
    key = jax.random.PRNGKey(0)
    configs = PenaltyConfig(
        penalty=penalty,
        kernel="gaussian",
        estimator=estimator,
        sigma_rule=sigma_rule,
        alpha=jnp.asarray([0.0, 1.0, 4.0]),
        sigma=jnp.asarray([0.5, 1.0, 2.0]),
        epsilon=jnp.asarray([0.05, 0.2, 0.5]),
    )
    axes = configs.vmap_axes(alpha=0, sigma=0, epsilon=0)

    def f(cfg):
        return policy_loss(cfg, lp_new, lp_old, adv, mo, so, mn, sn, key=key)

    @fast_jit
    def run(configs):
        batched = jax.vmap(f, in_axes=(axes,))(configs)
        pick = lambda i: configs.replace(
            alpha=configs.alpha[i], sigma=configs.sigma[i], epsilon=configs.epsilon[i]
        )
        looped = [f(pick(i)) for i in range(3)]
        return batched, looped

    (losses, diag), looped = run(configs)
    assert losses.shape == (3,) and np.all(np.isfinite(np.asarray(losses)))
    for i, (loss_i, diag_i) in enumerate(looped):
        assert float(losses[i]) == pytest.approx(float(loss_i), rel=1e-5, abs=1e-6)
        for k in DIAGNOSTIC_KEYS:
            assert float(diag[k][i]) == pytest.approx(float(diag_i[k]), rel=1e-5, abs=1e-6)
    losses = np.asarray(losses)
    if penalty == "cim":  # alpha is used: the loss grows with it (CIM > 0 here)
        assert np.all(np.diff(losses) > 0)
        if sigma_rule == "fixed":
            np.testing.assert_allclose(np.asarray(diag["sigma"]), [0.5, 1.0, 2.0])
    if penalty == "clip":  # epsilon is used: fewer samples clipped as it grows
        frac = np.asarray(diag["clip_fraction"])
        assert np.all(np.diff(frac) <= 0) and frac[0] > frac[-1]


# --------------------------------------------------------------------------- critic, entropy


def test_value_loss_unclipped_and_clipped():
    v = jnp.asarray([1.0, 2.0, 3.0, 0.0])
    ret = jnp.asarray([1.5, 1.0, 3.0, 2.0])
    old = jnp.asarray([1.0, 1.0, 2.0, 0.5])
    assert float(value_loss(v, ret)) == pytest.approx(0.5 * np.mean([0.25, 1.0, 0.0, 4.0]))
    # eps = 0.2: V_clip = old + clip(V - old, -0.2, 0.2) = [1.0, 1.2, 2.2, 0.3]
    #   (V_clip - R)^2 = [0.25, 0.04, 0.64, 2.89]; max with [0.25, 1, 0, 4] -> [0.25, 1, 0.64, 4]
    got = float(value_loss(v, ret, old, clip_epsilon=0.2))
    assert got == pytest.approx(0.5 * np.mean([0.25, 1.0, 0.64, 4.0]), rel=1e-6)
    with pytest.raises(ValueError, match="old_values"):
        value_loss(v, ret, clip_epsilon=0.2)


def test_gaussian_entropy_matches_distrax():
    std = jnp.asarray(np.exp(np.random.default_rng(0).normal(size=(5, 3))), jnp.float32)
    ent = fast_jit(lambda s: distrax.MultivariateNormalDiag(jnp.zeros_like(s), s).entropy())
    np.testing.assert_allclose(
        np.asarray(fast_jit(gaussian_entropy)(std)), np.asarray(ent(std)), rtol=1e-5
    )
    assert float(gaussian_entropy(jnp.ones((1,)))) == pytest.approx(
        0.5 * math.log(2 * math.pi * math.e)
    )


def test_options_past_the_policies_are_keyword_only():
    a, adv, mo, so = _batch(6)
    lp = _log_prob(a, mo, so)
    with pytest.raises(TypeError, match="positional"):
        policy_loss(PenaltyConfig(penalty="kl"), lp, lp, adv, mo, so, mo, so, 0.7)
    with pytest.raises(TypeError, match="positional"):
        policy_cim(mo, so, mo, so, "gaussian", 1.0, "params")
