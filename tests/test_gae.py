"""GAE with separate termination and truncation, time-major ``[T, ...]``."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax import gae

# XLA's CPU backend optimisation dominates the compile time of these tiny programs.
_gae = jax.jit(gae, compiler_options={"xla_backend_optimization_level": 0})


def _gae_reference(rewards, values, next_values, terminated, truncated, gamma, lam):
    """Forward sums in plain Python: A_t = sum_l (gamma lam)^l delta_{t+l} until an episode end.

    delta_t = r_t + gamma (1 - term_t) V(s'_t) - V(s_t); the sum stops after the first step
    that terminated or was truncated (the next step belongs to another episode).
    """
    rewards, values, next_values = (
        np.asarray(v, np.float64) for v in (rewards, values, next_values)
    )
    terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
    t_len = rewards.shape[0]
    flat = lambda a: a.reshape(t_len, -1)
    r, v, nv, te, tr = (flat(a) for a in (rewards, values, next_values, terminated, truncated))
    adv = np.zeros_like(r)
    for n in range(r.shape[1]):
        for t in range(t_len):
            total, weight = 0.0, 1.0
            for k in range(t, t_len):
                delta = r[k, n] + gamma * (0.0 if te[k, n] else nv[k, n]) - v[k, n]
                total += weight * delta
                if te[k, n] or tr[k, n]:
                    break
                weight *= gamma * lam
            adv[t, n] = total
    return adv.reshape(rewards.shape)


def _rollout(seed, shape):
    rng = np.random.default_rng(seed)
    rewards = rng.normal(size=shape).astype(np.float32)
    values = rng.normal(size=shape).astype(np.float32)
    next_values = rng.normal(size=shape).astype(np.float32)
    terminated = rng.uniform(size=shape) < 0.15
    truncated = (rng.uniform(size=shape) < 0.15) & ~terminated
    return rewards, values, next_values, terminated, truncated


@pytest.mark.parametrize("shape", [(12, 4), (9, 2, 3)])
@pytest.mark.parametrize("gamma,lam", [(0.99, 0.95), (0.9, 1.0), (0.5, 0.0)])
def test_gae_matches_python_loop(shape, gamma, lam):
    r, v, nv, te, tr = _rollout(0, shape)
    # Make sure episode ends happen in the middle of the window, of both kinds.
    te[3, 0], tr[3, 0] = True, False
    tr[5, 0], te[5, 0] = True, False
    assert te[1:-1].any() and tr[1:-1].any()
    adv, ret = _gae(r, v, nv, jnp.asarray(te), jnp.asarray(tr), gamma, lam)
    assert adv.shape == ret.shape == shape
    ref = _gae_reference(r, v, nv, te, tr, gamma, lam)
    np.testing.assert_allclose(np.asarray(adv), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(ret), ref + v, rtol=1e-5, atol=1e-5)


def test_gae_hand_checked():
    """T = 3, one env: truncation at t = 0, termination at t = 2, gamma = 0.5, lam = 0.5.

    deltas: t=0: 1 + 0.5 * 4 - 1 = 2 (bootstraps from s'_0 though truncated)
            t=1: 2 + 0.5 * 2 - 1 = 2
            t=2: 3 + 0 (terminated) - 2 = 1
    A_2 = 1, A_1 = 2 + 0.25 * 1 = 2.25, A_0 = 2 (trace cut by the truncation).
    """
    rewards = jnp.asarray([[1.0], [2.0], [3.0]])
    values = jnp.asarray([[1.0], [1.0], [2.0]])
    next_values = jnp.asarray([[4.0], [2.0], [5.0]])
    terminated = jnp.asarray([[False], [False], [True]])
    truncated = jnp.asarray([[True], [False], [False]])
    adv, ret = _gae(rewards, values, next_values, terminated, truncated, 0.5, 0.5)
    np.testing.assert_allclose(np.asarray(adv)[:, 0], [2.0, 2.25, 1.0], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret)[:, 0], [3.0, 3.25, 3.0], rtol=1e-6)


def test_gae_lambda_one_is_bootstrapped_discounted_return():
    """The paper's estimator: R_t = sum_k gamma^k r_{t+k} + gamma^(T-t) V(s_T).

    docs/PAPER.md, section 9 (advantages of the 32-step window, no GAE, i.e. lambda = 1).
    """
    t_len, gamma = 32, 0.9
    r, v, nv, _, _ = _rollout(1, (t_len, 2))
    none = np.zeros((t_len, 2), bool)
    # A window without episode ends: next_values[t] = values[t + 1] inside it.
    nv[:-1] = v[1:]
    adv, ret = _gae(r, v, nv, jnp.asarray(none), jnp.asarray(none), gamma, 1.0)
    expected = np.zeros((t_len, 2))
    running = nv[-1].astype(np.float64)
    for t in reversed(range(t_len)):
        running = r[t] + gamma * running
        expected[t] = running
    np.testing.assert_allclose(np.asarray(ret), expected, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(np.asarray(adv), expected - v, rtol=1e-4, atol=1e-4)


def test_gae_termination_vs_truncation_at_last_step():
    r = jnp.asarray([[1.0]])
    v = jnp.asarray([[0.5]])
    nv = jnp.asarray([[10.0]])
    f, t = jnp.asarray([[False]]), jnp.asarray([[True]])
    adv_term, _ = _gae(r, v, nv, t, f, 0.9, 0.95)
    adv_trunc, _ = _gae(r, v, nv, f, t, 0.9, 0.95)
    assert float(adv_term[0, 0]) == pytest.approx(1.0 - 0.5)  # no bootstrap
    assert float(adv_trunc[0, 0]) == pytest.approx(1.0 + 9.0 - 0.5)  # bootstraps from s'


def test_gae_rejects_mismatched_shapes_and_int_values():
    r, v, nv, te, tr = (jnp.asarray(a) for a in _rollout(2, (6, 3)))
    with pytest.raises(AssertionError, match="one time-major shape"):
        _gae(r[:, 0], v, nv, te, tr, 0.9, 0.95)  # [T] rewards would broadcast silently
    with pytest.raises(AssertionError, match="one time-major shape"):
        _gae(r, v, nv, te[:5], tr, 0.9, 0.95)
    with pytest.raises(AssertionError, match="floats"):
        _gae(r, v.astype(jnp.int32), nv, te, tr, 0.9, 0.95)
    with pytest.raises(AssertionError, match="T >= 1"):
        gae(*(jnp.zeros(()) for _ in range(5)), 0.9, 0.95)
