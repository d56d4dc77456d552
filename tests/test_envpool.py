"""The envpool backend: the reset-step mask, bootstrapping, run_loop, grid rows, the missing
envpool error; and the shared update's validity mask it relies on (no envpool needed)."""

from __future__ import annotations

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax.envpool import envs as epenvs
from cimppo_jax.envpool.envs import INSTALL_HINT, EnvpoolNotInstalledError
from cimppo_jax.ppo.agent import make_network
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.gae import gae
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.ppo.rows import seed_keys, sub_env_seeds
from cimppo_jax.ppo.update import Transition, init_learner, make_update
from cimppo_jax.runs.loop import RunOptions

NET = NetworkConfig(actor_widths=(8,), critic_widths=(8,))
PPO = PPOConfig(
    num_epochs=2, num_minibatches=4, network=NET, normalize_obs=True, normalize_reward=True
)
LIMIT = 5  # Pendulum-v1 episodes of 5 steps: a reset step every 6 pool steps


def needs_envpool():
    return pytest.importorskip("envpool")


# --- the shared update's mask (no envpool) ----------------------------------------------


def _batch(key, t=6, n=4, obs=3, act=1):
    k = jax.random.split(key, 4)
    o = jax.random.normal(k[0], (t, n, obs))
    truncated = np.zeros((t, n), np.float32)
    truncated[2, :] = 1.0  # an episode ends at t=2 in every env; t=3 is the reset step
    valid = np.ones((t, n), np.float32)
    valid[3, :] = 0.0
    return Transition(
        obs=o,
        action=jax.random.normal(k[1], (t, n, act)),
        reward=jax.random.normal(k[2], (t, n)),
        terminated=jnp.zeros((t, n)),
        truncated=jnp.asarray(truncated),
        next_obs=jnp.roll(o, -1, axis=0),
        valid=jnp.asarray(valid),
    )


@pytest.fixture(scope="module")
def update_fn():
    network = make_network(PPO, 1)
    hp = Hyperparams(gamma=0.9)
    learner = init_learner(network, PPO, hp, 3, jax.random.PRNGKey(0), num_envs=4)
    return jax.jit(make_update(network, PPO)), learner, hp


def _close(a, b, rtol=1e-5, atol=1e-6):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def test_an_all_ones_mask_is_the_update_without_one(update_fn):
    update, learner, hp = update_fn
    batch = _batch(jax.random.PRNGKey(1)).replace(valid=None)
    plain = update(learner, batch, hp)
    ones = update(learner, batch.replace(valid=jnp.ones_like(batch.reward)), hp)
    _close(plain, ones)


def test_a_masked_step_weighs_nothing_in_the_update(update_fn):
    # Whatever a masked step holds, the update (parameters, both normalisers, metrics) is
    # the same: GAE cut the trace before it and every statistic weighs it zero.
    update, learner, hp = update_fn
    batch = _batch(jax.random.PRNGKey(2))
    junk = batch.replace(
        obs=batch.obs.at[3].set(7.0),
        action=batch.action.at[3].set(-3.0),
        reward=batch.reward.at[3].set(50.0),
        next_obs=batch.next_obs.at[3].set(-9.0),
    )
    _close(update(learner, batch, hp), update(learner, junk, hp), rtol=1e-4, atol=1e-5)


# --- the envpool rollout against raw envpool stepping -----------------------------------


@pytest.fixture(scope="module")
def rollout_run():
    """Two rollouts of the trainer on one pool, replayed on a raw pool with the same seeds."""
    needs_envpool()
    from cimppo_jax.compat import training_jit
    from cimppo_jax.envpool.trainer import (
        EnvpoolTrainConfig,
        compiled_init,
        init_carry,
        make_rollout,
    )

    config = EnvpoolTrainConfig(
        env="Pendulum-v1", num_envs=2, unroll_length=16, total_steps=32, max_episode_steps=LIMIT
    )
    config = config.replace(ppo=PPO)
    spec = epenvs.pool_spec("Pendulum-v1", LIMIT)
    seeds = sub_env_seeds([3], 2)
    pool = epenvs.make_pool("Pendulum-v1", 2, seeds, LIMIT)
    pool.async_reset()
    obs0 = pool.recv()[0]
    handle, _, _, step = pool.xla()
    rollout = training_jit(make_rollout(config, step, spec, 1))
    state = compiled_init(PPO, 1, 3, False)(config.hparams, seed_keys([3]), 2, 1)
    carry = init_carry(handle, obs0)
    batches, stats = [], []
    for i in range(2):  # the second continues the first's episodes
        keys = seed_keys([10 + i])
        carry, batch, st = rollout(state.learner.params, keys, carry)
        batches.append(jax.tree.map(np.asarray, batch))
        stats.append(jax.tree.map(np.asarray, st))
    pool.close()
    batch = jax.tree.map(lambda *x: np.concatenate(x), *batches)  # [2T, 1, E, ...]
    raw = epenvs.make_pool("Pendulum-v1", 2, seeds, LIMIT)
    obs, _ = raw.reset()
    replay = {"obs": [], "reward": [], "terminated": [], "truncated": [], "elapsed": []}
    for a in batch.action[:, 0]:
        env_a = np.asarray(epenvs.to_env_action(a, spec.action_low, spec.action_high))
        obs, reward, terminated, truncated, info = raw.step(env_a)
        for k, v in zip(
            replay, (obs, reward, terminated, truncated, info["elapsed_step"]), strict=True
        ):
            replay[k].append(np.array(v))
    raw.close()
    replay = {k: np.stack(v) for k, v in replay.items()}
    return obs0, batch, [np.concatenate(x) for x in zip(*stats, strict=True)], replay


def test_the_rollout_is_envpool_stepped_with_its_actions(rollout_run):
    _, batch, _, replay = rollout_run
    np.testing.assert_allclose(batch.reward[:, 0], replay["reward"], rtol=1e-6)
    np.testing.assert_allclose(batch.next_obs[:, 0], replay["obs"], rtol=1e-6)
    assert np.array_equal(batch.truncated[:, 0], replay["truncated"])


def test_reset_steps_are_masked_and_nothing_else(rollout_run):
    _, batch, _, replay = rollout_run
    done = np.logical_or(replay["terminated"], replay["truncated"])
    after_done = np.zeros_like(done)
    after_done[1:] = done[:-1]  # the hand rule: the step after an episode's end
    valid = batch.valid[:, 0].astype(bool)
    assert np.array_equal(~valid, after_done)
    assert (~valid).sum() >= 4  # 32 steps of 6-step cycles, in both rollouts
    assert np.all(replay["reward"][~valid] == 0.0) and np.all(replay["elapsed"][~valid] == 0)
    # GAE cuts at the step before each reset step, so nothing of it reaches a valid step.
    vals = np.random.default_rng(0).normal(size=batch.reward[:, 0].shape).astype(np.float32)
    args = (batch.terminated[:, 0], batch.truncated[:, 0], 0.9, 0.95)
    adv, _ = gae(jnp.asarray(batch.reward[:, 0]), jnp.asarray(vals), jnp.asarray(vals), *args)
    junk_r = np.where(valid, batch.reward[:, 0], 99.0)
    junk_v = np.where(valid, vals, -99.0)
    adv2, _ = gae(jnp.asarray(junk_r), jnp.asarray(junk_v), jnp.asarray(vals), *args)
    np.testing.assert_allclose(np.asarray(adv)[valid], np.asarray(adv2)[valid], rtol=1e-6)


def test_episode_returns_and_lengths_equal_a_hand_count(rollout_run):
    _, _, (ret_sum, len_sum, count), replay = rollout_run
    done = np.logical_or(replay["terminated"], replay["truncated"])
    returns, lengths, ret, length = [], [], np.zeros(2), np.zeros(2, int)
    for t in range(done.shape[0]):
        counts = ~(done[t - 1] if t else np.zeros(2, bool))  # not the reset step
        ret += counts * replay["reward"][t]
        length += counts
        for i in np.flatnonzero(done[t]):
            returns.append(ret[i])
            lengths.append(length[i])
            ret[i], length[i] = 0.0, 0
    assert lengths and set(lengths) == {LIMIT}
    assert count.sum() == len(returns)
    assert len_sum.sum() == sum(lengths)
    np.testing.assert_allclose(ret_sum.sum(), sum(returns), rtol=1e-5)


def test_truncation_bootstraps_from_the_true_final_obs(rollout_run):
    obs0, batch, _, replay = rollout_run
    t_end = np.flatnonzero(batch.truncated[:, 0, 0])
    assert t_end.size and np.all(batch.valid[t_end + 1, 0, 0] == 0)
    final, reset = batch.next_obs[t_end, 0, 0], batch.next_obs[t_end + 1, 0, 0]
    np.testing.assert_allclose(final, replay["obs"][t_end, 0], rtol=1e-6)
    np.testing.assert_allclose(batch.obs[t_end + 1, 0, 0], final)  # the reset step's input
    assert np.all(np.abs(final - reset).max(axis=-1) > 1e-3)  # not the next episode's start
    np.testing.assert_allclose(batch.obs[0, 0], obs0)


# --- the runner: rows, resume, grid ------------------------------------------------------


def _config():
    from cimppo_jax.envpool.trainer import EnvpoolTrainConfig

    return EnvpoolTrainConfig(
        env="Pendulum-v1",
        num_envs=2,
        unroll_length=16,
        total_steps=4 * 32,
        max_episode_steps=LIMIT,
        num_eval_episodes=2,
        ppo=PPO,
    )


GRID = {"actor_lr": [1e-3, 3e-4]}
OPTIONS = RunOptions(chunk_updates=2, eval_every=0, progress=False)


def _rows(out_dir):
    with open(out_dir / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_a_run_stops_restores_exactly_and_resumes_without_gaps(tmp_path):
    needs_envpool()
    import dataclasses

    from cimppo_jax.envpool.runner import run_envpool

    config = _config()
    first = run_envpool(
        config,
        [0, 1],
        out_dir=tmp_path,
        grid=GRID,
        options=dataclasses.replace(OPTIONS, stop_after=2),
    )
    assert first.updates_done == 2 and not first.complete
    # A resume that trains nothing returns the checkpoint: the same parameters.
    same = run_envpool(
        config,
        [0, 1],
        out_dir=tmp_path,
        grid=GRID,
        resume=True,
        options=dataclasses.replace(OPTIONS, stop_after=2),
    )
    for a, b in zip(jax.tree.leaves(first.state), jax.tree.leaves(same.state), strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    rest = run_envpool(config, [0, 1], out_dir=tmp_path, grid=GRID, resume=True, options=OPTIONS)
    assert rest.complete and rest.final_eval is not None
    rows = _rows(tmp_path)
    assert len(rows) == 4 * 4  # 4 rows (2 points x 2 seeds) x 4 updates, none twice
    keyed = sorted((r["actor_lr"], r["seed"], int(r["update"])) for r in rows)
    assert len(set(keyed)) == len(rows)
    assert {r["actor_lr"] for r in rows} == {"0.001", "0.0003"}
    assert rows[0]["env"] == "Pendulum-v1" and rows[-1]["eval_return"] != ""
    by_update = [r for r in rows if r["update"] == "1"]
    assert [int(r["seed"]) for r in by_update] == [0, 1, 0, 1]  # point-major rows
    # Common random numbers: at update 1 the points' rows of a seed acted identically.
    ret = {(r["actor_lr"], r["seed"]): float(r["episode_return"]) for r in by_update}
    assert ret[("0.001", "0")] == ret[("0.0003", "0")] != ret[("0.001", "1")]
    assert all(float(r["episode_length"]) == LIMIT for r in by_update)
    assert all(int(r["step"]) == 32 * int(r["update"]) for r in rows)
    # The run's policy files act as its deterministic evaluation (cimppo_jax.policy).
    from cimppo_jax import load_policy
    from cimppo_jax.envpool.envs import pool_spec
    from cimppo_jax.envpool.trainer import compiled_mean_policy

    spec = pool_spec(config.env, config.max_episode_steps)
    mean_policy = compiled_mean_policy(
        config.ppo, spec.action_dim, spec.action_low, spec.action_high
    )
    obs = np.random.default_rng(0).normal(size=(4 * 3, spec.obs_size)).astype(np.float32)
    want = np.asarray(mean_policy(rest.state.learner.params, obs)).reshape(4, 3, -1)
    for i, (lr, seed) in enumerate([(1e-3, 0), (1e-3, 1), (3e-4, 0), (3e-4, 1)]):
        policy = load_policy(tmp_path, seed=seed, actor_lr=lr)
        got = np.asarray(policy.act_batch(obs.reshape(4, 3, -1)[i]))
        np.testing.assert_allclose(got, want[i], atol=1e-6)


# --- configuration and the missing-envpool error ------------------------------------------


def test_choosing_the_backend_without_envpool_is_one_line_naming_the_fix(monkeypatch, tmp_path):
    monkeypatch.setattr(epenvs, "envpool_available", lambda: False)
    from cimppo_jax.envpool.trainer import EnvpoolTrainConfig

    with pytest.raises(EnvpoolNotInstalledError) as err:
        EnvpoolTrainConfig(env="Pendulum-v1")
    message = str(err.value)
    assert INSTALL_HINT in message and "\n" not in message
    assert list(tmp_path.iterdir()) == []


def test_a_gym_preset_becomes_an_envpool_config():
    needs_envpool()
    from cimppo_jax.envpool.trainer import envpool_config
    from cimppo_jax.gym.presets import make_config

    gym_config = make_config("tuned", "Pendulum-v1", "clip")
    config = envpool_config(gym_config)
    assert (config.num_envs, config.unroll_length) == (gym_config.num_envs, 1024)
    assert config.ppo == gym_config.ppo and config.hparams == gym_config.hparams
    with pytest.raises(ValueError, match="invalid env"):
        envpool_config(gym_config, env="CartPole-v1")


@pytest.mark.slow
def test_the_tuned_pendulum_preset_learns_on_envpool(tmp_path):
    # An untrained (or random) policy scores about -1200 on Pendulum-v1; -400 needs a
    # policy that swings up and holds. 300k steps, one seed: about a minute on 2 cores.
    needs_envpool()
    from cimppo_jax.envpool.runner import run_envpool
    from cimppo_jax.envpool.trainer import envpool_config
    from cimppo_jax.gym.presets import make_config

    config = envpool_config(make_config("tuned", "Pendulum-v1", "clip"), num_eval_episodes=20)
    result = run_envpool(
        config, [0], out_dir=tmp_path, options=RunOptions(chunk_updates=10, progress=False)
    )
    assert result.complete and float(result.final_eval["eval_return"][0]) > -400
