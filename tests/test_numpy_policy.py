"""The NumPy actor equals the JAX one (apply_agent) for every architecture setting."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cimppo_jax  # noqa: F401 - sets the XLA flags before the first computation
from cimppo_jax.gym.numpy_policy import actor_forward, gaussian_log_prob, host_actor
from cimppo_jax.ppo.agent import apply_agent, init_agent
from cimppo_jax.ppo.networks import ACTIVATIONS, NetworkConfig, policy_distribution
from cimppo_jax.ppo.normalizer import update_running_stats

OBS, ACT = 5, 3


def _params(config, key, normalize_obs, seeds=None):
    network = config.make(ACT)

    def one(k):
        params = init_agent(network, OBS, k)
        if normalize_obs:  # non-trivial statistics: shifted, scaled, some clipped
            data = 3.0 + 2.0 * jax.random.normal(jax.random.fold_in(k, 1), (64, OBS))
            params = params.replace(obs_stats=update_running_stats(params.obs_stats, data))
        # move every weight away from its init so the heads are not ~0
        leaves, tree = jax.tree.flatten(params.network)
        noise = [
            0.3 * jax.random.normal(jax.random.fold_in(k, 2 + i), x.shape)
            for i, x in enumerate(leaves)
        ]
        return params.replace(
            network=jax.tree.unflatten(tree, [a + b for a, b in zip(leaves, noise, strict=True)])
        )

    if seeds is None:
        return network, one(key)
    return network, jax.vmap(one)(jax.random.split(key, seeds))


CASES = [dict(activation=a) for a in ACTIVATIONS] + [
    dict(shared_torso=True, activation="relu"),
    dict(state_dependent_std=True, activation="tanh", min_std=0.05),
    dict(shared_torso=True, state_dependent_std=True, activation="gelu"),
]


@pytest.mark.parametrize("normalize_obs", [False, True])
@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(f"{k}={v}" for k, v in c.items()))
def test_numpy_forward_equals_apply_agent(case, normalize_obs):
    config = NetworkConfig(actor_widths=(8, 6), critic_widths=(4,), **case)
    network, params = _params(config, jax.random.PRNGKey(0), normalize_obs)
    obs = 3.0 + 4.0 * np.asarray(jax.random.normal(jax.random.PRNGKey(1), (7, OBS)))
    obs[0, 0] = 1e3  # far outside the statistics: the normaliser clips it
    mean, std, _ = apply_agent(network, params, jnp.asarray(obs), normalize_obs)
    actor = host_actor(params, config, normalize_obs)
    np_mean, np_std = actor_forward(actor, obs)
    assert np_mean.dtype == np_std.dtype == np.float32
    np.testing.assert_allclose(np_mean, mean, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np_std, std, rtol=1e-5, atol=1e-5)
    assert np.ptp(np.asarray(mean)) > 1e-2  # the comparison is not between two near-zeros


def test_seed_axis_uses_each_seeds_own_weights():
    config = NetworkConfig(actor_widths=(8,), critic_widths=(4,), state_dependent_std=True)
    network, params = _params(config, jax.random.PRNGKey(3), True, seeds=3)
    obs = np.asarray(jax.random.normal(jax.random.PRNGKey(4), (3, 4, OBS)))
    mean, std, _ = jax.vmap(lambda p, o: apply_agent(network, p, o, True))(params, obs)
    np_mean, np_std = actor_forward(host_actor(params, config, True), obs)
    assert np_mean.shape == (3, 4, ACT)
    np.testing.assert_allclose(np_mean, mean, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np_std, std, rtol=1e-5, atol=1e-5)
    assert not np.allclose(np_mean[0], np_mean[1])


def test_log_prob_equals_distrax():
    rng = np.random.default_rng(0)
    mean = rng.normal(size=(6, ACT)).astype(np.float32)
    std = rng.uniform(0.1, 2.0, size=(6, ACT)).astype(np.float32)
    action = (mean + std * rng.normal(size=(6, ACT))).astype(np.float32)
    expected = policy_distribution(mean, std).log_prob(action)
    np.testing.assert_allclose(gaussian_log_prob(action, mean, std), expected, rtol=1e-5, atol=1e-5)
