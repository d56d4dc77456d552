"""Gymnasium host loop: seeds vmapped, reward normalisation, evaluation, video."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from cimppo_jax.gym.trainer import GymTrainConfig, GymTrainer
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.ppo.update import lr_fraction

NET = NetworkConfig(actor_widths=(16,), critic_widths=(16,))
PPO = PPOConfig(num_epochs=2, num_minibatches=4, network=NET)


def pendulum_config(penalty="cim", **kw):
    hp = Hyperparams(
        actor_lr=1e-3,
        critic_lr=1e-3,
        gamma=0.9,
        penalty=PenaltyConfig(penalty=penalty, kernel="triangular"),
    )
    base = dict(
        env="Pendulum-v1",
        num_envs=2,
        unroll_length=32,
        total_steps=256,
        ppo=PPO,
        hparams=hp,
        num_eval_episodes=2,
        max_episode_steps=50,
    )
    return GymTrainConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def three_seeds():
    """Seeds [0, 1, 0] for two updates; normalize_reward exercises the reward scaler."""
    ppo = dataclasses.replace(PPO, normalize_reward=True)
    trainer = GymTrainer(pendulum_config(ppo=ppo), seeds=[0, 1, 0])
    state = trainer.init_state()
    history = []
    for _ in range(2):
        state, metrics = trainer.train_step(state)
        history.append(metrics)
    yield trainer, state, history
    trainer.close()


def test_seeds_equal_and_different(three_seeds):
    _, state, history = three_seeds
    leaves = jax.tree.leaves(state)
    for leaf in leaves:
        np.testing.assert_array_equal(np.asarray(leaf)[0], np.asarray(leaf)[2])
    params = jax.tree.leaves(state.learner.params.network)
    assert any(not np.allclose(np.asarray(p)[0], np.asarray(p)[1]) for p in params)
    for m in history:
        for k in ("policy_loss", "value_loss", "beta"):
            assert m[k].shape == (3,)
            assert m[k][0] == m[k][2]
        assert m["policy_loss"][0] != m["policy_loss"][1]
    assert list(history[-1]["step"]) == [128, 128, 128]
    assert np.asarray(state.learner.num_updates).tolist() == [2, 2, 2]
    # 50-step time limit, 2 envs x 64 steps: one episode each, counted per seed
    assert history[-1]["episodes"].tolist() == [2, 2, 2]
    assert np.all(np.isfinite(history[-1]["episode_return"]))
    assert float(np.asarray(state.learner.reward_stats.count)[0]) == 128


def test_annealed_learning_rates(three_seeds):
    trainer, state, _ = three_seeds
    one = jax.tree.map(lambda x: x[0], state.learner)
    assert float(lr_fraction(one, trainer.config.ppo)) == 1.0  # not annealed
    annealed = GymTrainer(pendulum_config(ppo=dataclasses.replace(PPO, anneal_lr=True)), [0])
    fresh = jax.tree.map(lambda x: x[0], annealed.init_state().learner)
    assert annealed.config.num_updates == 4 and int(fresh.horizon) == 4
    assert float(lr_fraction(fresh, annealed.config.ppo)) == 1.0
    half = fresh.replace(num_updates=fresh.num_updates + 2)
    assert float(lr_fraction(half, annealed.config.ppo)) == pytest.approx(0.5)
    past = fresh.replace(num_updates=fresh.num_updates + 9)
    assert float(lr_fraction(past, annealed.config.ppo)) == pytest.approx(0.25)  # floor 1/U


def test_evaluate_and_gif(three_seeds, tmp_path):
    trainer, state, _ = three_seeds
    returns, lengths = trainer.evaluate(state.learner.params)
    assert returns.shape == lengths.shape == (3, 2)
    np.testing.assert_array_equal(lengths, 50)
    np.testing.assert_array_equal(returns[0], returns[2])  # same seed, same policy and envs
    again, _ = trainer.evaluate(state.learner.params)
    np.testing.assert_array_equal(returns, again)  # deterministic
    path, ret, length = trainer.record_episode(state.learner.params, tmp_path / "ep.gif", every=5)
    assert length == 50 and np.isfinite(ret)
    from PIL import Image

    with Image.open(path) as gif:
        assert gif.n_frames == 11


@pytest.mark.parametrize("normalize_obs", [False, True])
def test_numpy_collection_equals_the_jax_policy_path(normalize_obs):
    """Same noise, same actions and the same update from either acting path.

    Clip, not CIM: the triangular kernel's |x| has a kink where the new policy equals the
    old, so a 1e-7 difference in the old Gaussian flips the sign of its first gradient
    (the JAX path's old policy is bitwise the one the update recomputes, NumPy's is not).
    """
    net = NetworkConfig(actor_widths=(16,), critic_widths=(16,), state_dependent_std=True)
    ppo = dataclasses.replace(PPO, network=net, normalize_obs=normalize_obs)
    config = pendulum_config(penalty="clip", ppo=ppo)
    out = {}
    for host_policy in ("numpy", "jax"):
        trainer = GymTrainer(config, seeds=[0, 1], host_policy=host_policy)
        try:
            state = trainer.init_state()
            state, _ = trainer.train_step(state)  # moves the obs statistics off their init
            state, batch, episodes = trainer.collect(state)
            batch = jax.tree.map(np.copy, batch)  # the host buffers are reused
            state, metrics = trainer.update(state, batch, episodes)
            out[host_policy] = (batch, state, metrics)
        finally:
            trainer.close()
    (nb, ns, nm), (jb, js, jm) = out["numpy"], out["jax"]
    assert nb.log_prob is not None and jb.log_prob is None  # numpy hands the Gaussian over
    np.testing.assert_allclose(nb.action, jb.action, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(nb.obs, jb.obs, rtol=1e-4, atol=1e-4)
    for a, b in zip(
        jax.tree.leaves(ns.learner.params), jax.tree.leaves(js.learner.params), strict=True
    ):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-3, atol=1e-4)
    for k in ("policy_loss", "value_loss"):
        np.testing.assert_allclose(nm[k], jm[k], rtol=1e-3, atol=1e-4)


def test_host_policy_is_validated():
    with pytest.raises(ValueError, match="host_policy"):
        GymTrainer(pendulum_config(), host_policy="torch")


def test_save_frames_writes_a_gif(tmp_path):
    from cimppo_jax.gym.episodes import save_frames

    frames = [np.full((4, 4, 3), v, np.uint8) for v in (0, 255)]
    path = save_frames(frames, tmp_path / "two.gif", fps=10)
    assert (tmp_path / "two.gif").stat().st_size > 0 and path.endswith("two.gif")
