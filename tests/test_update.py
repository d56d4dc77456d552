"""The shared update: the penalty table, per-group gradient clipping, data-parallel axis,
learning-rate annealing and reward normalisation (the same code for both trainers)."""

from __future__ import annotations

import dataclasses
import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax import PENALTIES, PenaltyConfig, get_penalty, policy_loss
from cimppo_jax.penalties import Penalty, PolicyTerms, register_penalty, unregister_penalty
from cimppo_jax.ppo.agent import apply_agent, make_network
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig, policy_distribution
from cimppo_jax.ppo.normalizer import init_running_stats, update_running_stats
from cimppo_jax.ppo.update import Transition, init_learner, lr_fraction, make_update

OBS, ACT, T, N = 3, 2, 4, 8
NET = NetworkConfig(actor_widths=(8,), critic_widths=(8,))
PPO = PPOConfig(num_epochs=2, num_minibatches=2, network=NET, normalize_obs=True)


def batch(key, num_envs=N):
    k = jax.random.split(key, 4)
    obs = jax.random.normal(k[0], (T, num_envs, OBS))
    return Transition(
        obs=obs,
        action=jax.random.normal(k[1], (T, num_envs, ACT)),
        reward=jax.random.normal(k[2], (T, num_envs)),
        terminated=jnp.zeros((T, num_envs)),
        truncated=(jax.random.uniform(k[3], (T, num_envs)) < 0.2).astype(jnp.float32),
        next_obs=obs + 0.1,
    )


def learner_for(ppo, hparams, num_envs=N, num_updates=1):
    network = make_network(ppo, ACT)
    learner = init_learner(
        network,
        ppo,
        hparams,
        OBS,
        jax.random.PRNGKey(1),
        num_envs=num_envs,
        num_updates=num_updates,
    )
    return network, learner


def run_update(ppo, hparams, data, learner=None, num_updates=1):
    network, fresh = learner_for(ppo, hparams, data.reward.shape[1], num_updates)
    learner = fresh if learner is None else learner
    return jax.jit(make_update(network, ppo))(learner, data, hparams)


def tree_equal(a, b):
    return all(jax.tree.leaves(jax.tree.map(lambda x, y: bool(jnp.all(x == y)), a, b)))


# --- the penalty table -----------------------------------------------------------------


@pytest.fixture
def mean_shift_penalty():
    """A toy penalty registered for one test: E[r A] - alpha E[|mu_new - mu_old|^2]."""

    def objective(config, terms: PolicyTerms):
        shift = jnp.sum((terms.mean_new - terms.mean_old) ** 2, axis=-1)
        return jnp.mean(terms.ratio * terms.advantages - config.alpha * shift)

    def diagnostics(config, terms):
        return {"mean_shift": jnp.mean(jnp.sum((terms.mean_new - terms.mean_old) ** 2, -1))}

    register_penalty(Penalty("mean_shift", objective, fields=("alpha",), diagnostics=diagnostics))
    yield "mean_shift"
    unregister_penalty("mean_shift")


def test_builtin_penalties_in_order():
    assert list(PENALTIES) == ["clip", "kl", "cim", "cim_taylor", "cim_quadratic", "cim_adaptive"]
    assert get_penalty("kl").adapt is not None and get_penalty("clip").adapt is None
    with pytest.raises(ValueError, match=r"invalid penalty 'cmi'; valid choices are \['clip'"):
        get_penalty("cmi")
    with pytest.raises(ValueError, match="already registered"):
        register_penalty(get_penalty("clip"))
    with pytest.raises(ValueError, match="adapt and adapt_statistic go together"):
        Penalty("half", lambda c, t: 0.0, adapt=lambda c, b, v: b)


def test_a_registered_penalty_is_a_config_choice_and_drives_the_update(mean_shift_penalty):
    config = PenaltyConfig(penalty=mean_shift_penalty, alpha=3.0)
    m_old, s_old = jnp.zeros((5, 2)), jnp.ones((5, 2))
    m_new = m_old + 0.5
    adv = jnp.arange(5.0)
    loss, diag = policy_loss(config, jnp.zeros(5), jnp.zeros(5), adv, m_old, s_old, m_new, s_old)
    np.testing.assert_allclose(loss, -(adv.mean() - 3.0 * 0.5), rtol=1e-6)
    np.testing.assert_allclose(diag["mean_shift"], 0.5, rtol=1e-6)
    hp = Hyperparams(penalty=config)
    _, metrics = run_update(PPO, hp, batch(jax.random.PRNGKey(0)))
    assert "mean_shift" in metrics and np.isfinite(metrics["mean_shift"])
    assert "kl_after_update" not in metrics  # no adaptation registered
    unregister_penalty(mean_shift_penalty)
    with pytest.raises(ValueError, match="invalid penalty 'mean_shift'"):
        PenaltyConfig(penalty=mean_shift_penalty)
    register_penalty(Penalty(mean_shift_penalty, lambda c, t: jnp.mean(t.ratio)))


# --- gradient clipping per parameter group ---------------------------------------------


@pytest.mark.parametrize("grad_clip", ["per_group", "global"])
def test_a_huge_policy_penalty_leaves_the_critic_update_alone(grad_clip):
    """With per-group clipping the critic's step is the same for alpha 1 and 1e6."""
    ppo = dataclasses.replace(PPO, max_grad_norm=0.5, grad_clip=grad_clip)
    data = batch(jax.random.PRNGKey(2))
    out = []
    for alpha in (1.0, 1e6):
        hp = Hyperparams(actor_lr=1e-2, critic_lr=1e-2, penalty=PenaltyConfig(alpha=alpha))
        learner, metrics = run_update(ppo, hp, data)
        out.append((learner.params.network["params"], metrics))
    (small, m_small), (huge, m_huge) = out
    assert float(m_huge["cim"]) > 0  # the penalty did act (after the first minibatch)
    critic_same = tree_equal(small["critic_torso"], huge["critic_torso"]) and tree_equal(
        small["critic_head"], huge["critic_head"]
    )
    assert critic_same == (grad_clip == "per_group")
    assert not tree_equal(small["actor_mean"], huge["actor_mean"])


def test_ppo_config_validation():
    for kw, match in [
        (dict(grad_clip="norm"), "invalid grad_clip 'norm'; valid choices are"),
        (dict(normalize_reward=1), "normalize_reward must be a bool"),
        (dict(anneal_lr="yes"), "anneal_lr must be a bool"),
        (dict(num_epochs=0), "num_epochs must be a positive int, got 0"),
        (dict(network=dict(actor_widths=(8,))), "network must be a NetworkConfig"),
    ]:
        with pytest.raises(ValueError, match=match):
            PPOConfig(**kw)
    with pytest.raises(ValueError, match="actor_widths must be positive"):
        NetworkConfig(actor_widths=(0,))
    with pytest.raises(ValueError, match="invalid activation 'sine'"):
        NetworkConfig(activation="sine")


# --- learning-rate annealing and reward normalisation, in the update -------------------


def test_annealing_halfway_equals_half_the_rate():
    data = batch(jax.random.PRNGKey(3))
    hp = Hyperparams(actor_lr=1e-2, critic_lr=2e-2)
    annealed = dataclasses.replace(PPO, anneal_lr=True)
    _, learner = learner_for(annealed, hp, num_updates=4)
    halfway = learner.replace(num_updates=jnp.asarray(2, jnp.int32))
    assert float(lr_fraction(halfway, annealed)) == 0.5
    a, _ = run_update(annealed, hp, data, learner=halfway)
    half_hp = hp.replace(actor_lr=5e-3, critic_lr=1e-2)
    b, _ = run_update(PPO, half_hp, data, learner=halfway)
    chex.assert_trees_all_close(a.params.network, b.params.network, rtol=1e-6, atol=1e-7)
    c, _ = run_update(PPO, hp, data, learner=halfway)
    assert not tree_equal(a.params.network, c.params.network)


def test_reward_normalisation_in_the_shared_update():
    data = batch(jax.random.PRNGKey(4))
    ppo = dataclasses.replace(PPO, normalize_reward=True)
    learner, _ = run_update(ppo, Hyperparams(gamma=0.9), data)
    assert float(learner.reward_stats.count) == T * N
    assert learner.return_acc.shape == (N,)
    # The accumulator is the discounted return of each env, reset where an episode ended.
    acc = np.zeros(N)
    done = np.asarray(data.truncated)
    for t in range(T):
        acc = (acc * 0.9 + np.asarray(data.reward[t])) * (1 - done[t])
    np.testing.assert_allclose(learner.return_acc, acc, rtol=1e-5)
    plain, _ = run_update(PPO, Hyperparams(gamma=0.9), data)
    assert float(plain.reward_stats.count) == 0  # switched off: untouched


def test_brax_trainer_state_carries_the_reward_normaliser():
    from cimppo_jax.brax.trainer import TrainConfig, init_train_state

    ppo = dataclasses.replace(PPO, normalize_reward=True, anneal_lr=True)
    config = TrainConfig(num_envs=4, unroll_length=8, total_steps=4 * 8 * 3, ppo=ppo)
    shapes = jax.eval_shape(functools.partial(init_train_state, config), jax.random.PRNGKey(0))
    assert shapes.learner.return_acc.shape == (4,)
    assert shapes.learner.horizon.shape == ()


# --- data-parallel axis ----------------------------------------------------------------


def test_running_stats_pool_over_an_axis():
    x = jax.random.normal(jax.random.PRNGKey(5), (4, 6, 3)) * jnp.arange(1.0, 4.0)
    stats = update_running_stats(init_running_stats(3), x[:, :2] + 1.0)
    pooled = jax.vmap(
        lambda s, xi: update_running_stats(s, xi, axis_name="d"), in_axes=(None, 0), axis_name="d"
    )(stats, x)
    whole = update_running_stats(stats, x)
    for leaf_p, leaf_w in zip(jax.tree.leaves(pooled), jax.tree.leaves(whole), strict=True):
        np.testing.assert_allclose(leaf_p, np.broadcast_to(leaf_w, leaf_p.shape), rtol=1e-5)


@pytest.mark.parametrize("penalty", ["kl", "cim"])
def test_update_over_a_named_axis(penalty):
    """Shards of one batch on a vmapped axis: one step, identical parameters everywhere."""
    hp = Hyperparams(penalty=PenaltyConfig(penalty=penalty))
    ppo = dataclasses.replace(PPO, normalize_reward=True)
    network, learner = learner_for(ppo, hp, num_envs=N // 2)
    sharded = jax.jit(
        jax.vmap(make_update(network, ppo, axis_name="d"), in_axes=(None, 0, None), axis_name="d")
    )
    data = batch(jax.random.PRNGKey(6))
    shards = jax.tree.map(lambda x: jnp.stack([x[:, : N // 2], x[:, N // 2 :]]), data)
    out, metrics = sharded(learner, shards, hp)
    for leaf in jax.tree.leaves((out.params, out.opt_state, out.beta, out.reward_stats)):
        np.testing.assert_array_equal(leaf[0], leaf[1])
    for name, value in metrics.items():
        np.testing.assert_array_equal(value[0], value[1], err_msg=name)
    assert float(out.params.obs_stats.count[0]) == T * N  # pooled over both shards
    # Two identical shards take the single-device step on one of them.
    twins = jax.tree.map(lambda x: jnp.stack([x[:, : N // 2]] * 2), data)
    twin_out, _ = sharded(learner, twins, hp)
    single, _ = jax.jit(make_update(network, ppo))(
        learner, jax.tree.map(lambda x: x[:, : N // 2], data), hp
    )
    first = jax.tree.map(lambda x: x[0], twin_out.params.network)
    chex.assert_trees_all_close(first, single.params.network, rtol=2e-5, atol=1e-6)


def test_carried_old_policy_equals_recomputed():
    """The rollout's log-prob, Gaussian and value in the Transition: the same update."""
    hp = Hyperparams(penalty=PenaltyConfig(penalty="kl"))
    network, learner = learner_for(PPO, hp)
    data = batch(jax.random.PRNGKey(7))
    mean, std, value = jax.vmap(lambda o: apply_agent(network, learner.params, o, True))(data.obs)
    log_prob = policy_distribution(mean, std).log_prob(data.action)
    carried = data.replace(log_prob=log_prob, mean=mean, std=std, value=value)
    update = jax.jit(make_update(network, PPO))
    a, ma = update(learner, data, hp)
    b, mb = update(learner, carried, hp)
    chex.assert_trees_all_close(a.params, b.params, rtol=1e-5, atol=1e-6)
    chex.assert_trees_all_close(ma, mb, rtol=1e-4, atol=1e-6)
    # What is carried is used: a wrong value changes the advantages and the step.
    c, _ = update(learner, carried.replace(value=value + 1.0), hp)
    assert not tree_equal(a.params.network, c.params.network)
