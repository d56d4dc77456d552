"""ActorCritic, parameter labels, the policy distribution and the running normaliser."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from cimppo_jax import (
    ActorCritic,
    init_running_stats,
    normalize,
    policy_distribution,
    update_running_stats,
)
from cimppo_jax.ppo.networks import NetworkConfig, is_critic_param, param_labels

# XLA's CPU backend optimisation dominates the compile time of these tiny programs.
fast_jit = functools.partial(jax.jit, compiler_options={"xla_backend_optimization_level": 0})


def _init(model, obs_dim=3, batch=5, seed=0):
    """Parameters, observations and a jitted apply (eager Flax is slow to dispatch)."""
    obs = jnp.asarray(np.random.default_rng(seed).normal(size=(batch, obs_dim)), jnp.float32)
    params = fast_jit(model.init)(jax.random.PRNGKey(1), obs)
    return params, obs, fast_jit(model.apply)


def test_actor_critic_shapes_separate_torsos():
    model = ActorCritic(
        action_dim=2,
        config=NetworkConfig(actor_widths=(8, 8), critic_widths=(4,), init_log_std=-0.5),
    )
    params, obs, apply = _init(model)
    mean, std, value = apply(params, obs)
    assert mean.shape == std.shape == (5, 2) and value.shape == (5,)
    # Unbatched observation.
    m1, s1, v1 = apply(params, obs[0])
    assert m1.shape == s1.shape == (2,) and v1.shape == ()
    np.testing.assert_allclose(np.asarray(m1), np.asarray(mean[0]), rtol=1e-5, atol=1e-6)
    # A free log-std vector: the same std for every state, exp(init_log_std) + min_std.
    np.testing.assert_allclose(np.asarray(std), math.exp(-0.5) + 1e-6, rtol=1e-6)
    names = set(params["params"])
    assert names == {"actor_torso", "critic_torso", "actor_mean", "log_std", "critic_head"}
    assert params["params"]["critic_torso"]["Dense_0"]["kernel"].shape == (3, 4)
    assert params["params"]["actor_torso"]["Dense_1"]["kernel"].shape == (8, 8)


def test_actor_critic_shared_torso():
    model = ActorCritic(action_dim=3, config=NetworkConfig(actor_widths=(16,), shared_torso=True))
    params, obs, apply = _init(model, obs_dim=4)
    mean, std, value = apply(params, obs)
    assert mean.shape == std.shape == (5, 3) and value.shape == (5,)
    names = set(params["params"])
    assert names == {"torso", "actor_mean", "log_std", "critic_head"}
    assert params["params"]["critic_head"]["kernel"].shape == (16, 1)


def test_actor_critic_state_dependent_std():
    net = NetworkConfig(
        actor_widths=(8,), critic_widths=(8,), state_dependent_std=True, init_log_std=-1.0
    )
    model = ActorCritic(action_dim=2, config=net)
    params, obs, apply = _init(model)
    names = set(params["params"])
    assert "actor_log_std" in names and "log_std" not in names
    _, std, _ = apply(params, obs)
    assert std.shape == (5, 2)
    s = np.asarray(std)
    assert np.all(s > 0)
    # Starts near exp(init_log_std) but varies with the state.
    np.testing.assert_allclose(s, math.exp(-1.0), rtol=0.1)
    assert np.ptp(s, axis=0).max() > 0


def test_param_labels_and_multi_transform():
    for shared in (False, True):
        net = NetworkConfig(actor_widths=(4,), critic_widths=(4,), shared_torso=shared)
        model = ActorCritic(action_dim=2, config=net)
        params, _, _ = _init(model)
        labels = param_labels(params)
        flat = jax.tree_util.tree_flatten_with_path(labels)[0]
        for path, label in flat:
            top = path[1].key  # params["params"][module]...
            assert label == ("critic" if top.startswith("critic") else "actor"), (path, label)
            assert is_critic_param(path) == (label == "critic")
        assert {label for _, label in flat} == {"actor", "critic"}

    # The labels drive per-part optimisers: a zero critic rate leaves only the critic fixed.
    tx = optax.multi_transform({"actor": optax.sgd(1.0), "critic": optax.sgd(0.0)}, labels)
    grads = jax.tree_util.tree_map(jnp.ones_like, params)
    updates, _ = tx.update(grads, tx.init(params), params)
    for (path, u), (_, label) in zip(
        jax.tree_util.tree_flatten_with_path(updates)[0], flat, strict=True
    ):
        moved = np.any(np.asarray(u) != 0)
        assert moved == (label == "actor"), path


def test_policy_distribution_log_prob():
    mean = jnp.asarray([[0.0, 1.0], [2.0, -1.0]])
    std = jnp.asarray([[1.0, 0.5], [2.0, 1.5]])
    a = jnp.asarray([[0.3, 0.7], [1.0, 0.0]])
    dist = policy_distribution(mean, std)
    z = (np.asarray(a) - np.asarray(mean)) / np.asarray(std)
    ref = np.sum(-0.5 * z**2 - np.log(np.asarray(std)) - 0.5 * math.log(2 * math.pi), -1)
    np.testing.assert_allclose(np.asarray(dist.log_prob(a)), ref, rtol=1e-5)
    assert dist.event_shape == (2,)


# --------------------------------------------------------------------------- normaliser


def test_running_stats_match_numpy_over_batches():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=(n, 3)).astype(np.float32) for n in (7, 1, 20, 4)]
    batches.append(rng.normal(-1.0, 0.5, size=(2, 5, 3)).astype(np.float32))  # [T, N, obs]
    update = fast_jit(update_running_stats)
    stats = init_running_stats(3)
    assert float(stats.count) == 0.0 and stats.mean.shape == (3,)
    for b in batches:
        stats = update(stats, jnp.asarray(b))
    everything = np.concatenate([b.reshape(-1, 3) for b in batches]).astype(np.float64)
    assert float(stats.count) == everything.shape[0]
    np.testing.assert_allclose(np.asarray(stats.mean), everything.mean(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(stats.var), everything.var(0), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(stats.std), everything.std(0), rtol=1e-4)


def test_running_stats_weights_mask_rows():
    rng = np.random.default_rng(1)
    batch = rng.normal(size=(10, 2)).astype(np.float32)
    w = np.asarray([1, 0, 1, 1, 0, 0, 1, 1, 1, 0], np.float32)
    stats = update_running_stats(init_running_stats((2,)), jnp.asarray(batch), jnp.asarray(w))
    kept = batch[w > 0].astype(np.float64)
    assert float(stats.count) == kept.shape[0]
    np.testing.assert_allclose(np.asarray(stats.mean), kept.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(stats.var), kept.var(0), rtol=1e-4)


def test_normalize_standardises_and_clips():
    x = jnp.asarray([[1.0, -2.0], [3.0, 100.0]])
    empty = init_running_stats(2)
    np.testing.assert_allclose(np.asarray(normalize(empty, x, clip=5.0)), [[1, -2], [3, 5]])
    rng = np.random.default_rng(2)
    data = rng.normal(5.0, 3.0, size=(200, 2)).astype(np.float32)
    stats = update_running_stats(empty, jnp.asarray(data))
    z = np.asarray(normalize(stats, jnp.asarray(data), clip=10.0))
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(z.std(0), 1.0, rtol=1e-4)
    far = np.asarray(normalize(stats, jnp.asarray([[1e4, -1e4]]), clip=3.0))
    np.testing.assert_array_equal(far, [[3.0, -3.0]])


@pytest.mark.parametrize("shape", [(3,), (2, 2)])
def test_running_stats_feature_shapes(shape):
    stats = init_running_stats(shape)
    batch = jnp.arange(4 * math.prod(shape), dtype=jnp.float32).reshape((4,) + shape)
    stats = update_running_stats(stats, batch)
    assert stats.mean.shape == shape
    np.testing.assert_allclose(np.asarray(stats.mean), np.asarray(batch).mean(0), rtol=1e-6)
