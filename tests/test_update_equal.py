"""The live update against its frozen reference (``update_reference``): the same numbers.

Each case is a small config that takes the code paths a published preset takes (masked
envpool batches with the old policy recomputed, Brax batches carrying it, the penalties
and their adaptation, a vmapped grid of rows, a named data-parallel axis); the outputs of
the live ``make_update`` and of the reference must agree to float rounding.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import pytest
from update_reference import make_reference_update

from cimppo_jax import PenaltyConfig
from cimppo_jax.ppo.agent import apply_agent, make_network
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig, policy_distribution
from cimppo_jax.ppo.update import Transition, init_learner, make_update

OBS, ACT, T, N = 5, 2, 16, 8
PPO = PPOConfig(
    num_epochs=3,
    num_minibatches=4,
    network=NetworkConfig(actor_widths=(16, 16), critic_widths=(16, 16)),
    normalize_reward=True,
    anneal_lr=True,
)


def make_batch(key, masked=False, carried=None):
    k = jax.random.split(key, 6)
    obs = jax.random.normal(k[0], (T, N, OBS))
    ends = lambda key: (jax.random.uniform(key, (T, N)) < 0.1).astype(jnp.float32)
    batch = Transition(
        obs=obs,
        action=jax.random.normal(k[1], (T, N, ACT)),
        reward=jax.random.normal(k[2], (T, N)),
        terminated=ends(k[3]),
        truncated=ends(k[4]),
        next_obs=jax.random.normal(k[5], (T, N, OBS)),
    )
    if masked:
        batch = batch.replace(valid=1.0 - ends(jax.random.fold_in(key, 1)))
    if carried is not None:  # the rollout's policy, as the Brax trainer carries it
        network, params = carried
        mean, std, value = apply_agent(network, params, obs, True)
        log_prob = policy_distribution(mean, std).log_prob(batch.action)
        batch = batch.replace(log_prob=log_prob, mean=mean, std=std, value=value)
    return batch


CASES = {
    "envpool clip masked": (PPO, PenaltyConfig(penalty="clip"), True, False),
    "brax clip carried": (PPO, PenaltyConfig(penalty="clip"), False, True),
    "kl adaptive": (PPO, PenaltyConfig(penalty="kl"), True, False),
    "cim samples": (PPO, PenaltyConfig(penalty="cim", estimator="samples"), False, False),
    "cim_adaptive global clip": (
        dataclasses.replace(PPO, grad_clip="global", clip_value_loss=True),
        PenaltyConfig(penalty="cim_adaptive"),
        True,
        True,
    ),
}


def setup(ppo, penalty, masked, carried, seed=0):
    network = make_network(ppo, ACT)
    hp = Hyperparams(penalty=penalty)
    learner = init_learner(
        network, ppo, hp, OBS, jax.random.PRNGKey(seed), num_envs=N, num_updates=5
    )
    batch = make_batch(
        jax.random.PRNGKey(seed + 1), masked, (network, learner.params) if carried else None
    )
    return network, learner, batch, hp


def assert_same(got, want):
    chex.assert_trees_all_close(got, want, rtol=2e-5, atol=1e-6)


@pytest.mark.parametrize("case", list(CASES))
def test_two_updates_match_the_reference(case):
    ppo, penalty, masked, carried = CASES[case]
    network, learner, batch, hp = setup(ppo, penalty, masked, carried)
    live = jax.jit(make_update(network, ppo))
    ref = jax.jit(make_reference_update(network, ppo))
    a, b = learner, learner
    for _ in range(2):  # the second starts from a moved policy, Adam's moments and beta
        a, metrics_a = live(a, batch, hp)
        b, metrics_b = ref(b, batch, hp)
        assert_same(a, b)
        assert_same(metrics_a, metrics_b)


def test_a_vmapped_grid_matches_the_reference():
    """Rows of a grid (stacked learners, batches and hyper-parameters), as envpool's."""
    ppo, penalty, masked, carried = CASES["envpool clip masked"]
    rows = [setup(ppo, penalty, masked, carried, seed=s) for s in range(3)]
    network = rows[0][0]
    stack = lambda xs: jax.tree.map(lambda *x: jnp.stack(x), *xs)
    learner, batch = stack([r[1] for r in rows]), stack([r[2] for r in rows])
    hp = stack([r[3].replace(ent_coef=0.01 * i) for i, r in enumerate(rows)])
    got = jax.jit(jax.vmap(make_update(network, ppo)))(learner, batch, hp)
    want = jax.jit(jax.vmap(make_reference_update(network, ppo)))(learner, batch, hp)
    assert_same(got, want)


def test_a_named_axis_matches_the_reference():
    """Two shards of a batch on a vmapped named axis (the data-parallel update)."""
    ppo, penalty, masked, carried = CASES["kl adaptive"]
    network, learner, batch, hp = setup(ppo, penalty, masked, carried)
    shards = jax.tree.map(lambda x: jnp.stack([x[:, : N // 2], x[:, N // 2 :]]), batch)
    learner = learner.replace(return_acc=learner.return_acc[: N // 2])

    def sharded(make):
        update = make(network, ppo, axis_name="d")
        return jax.jit(jax.vmap(update, in_axes=(None, 0, None), axis_name="d"))

    got = sharded(make_update)(learner, shards, hp)
    want = sharded(make_reference_update)(learner, shards, hp)
    assert_same(got, want)
