"""Gymnasium adapter: episode boundaries on a hand-checkable env, ids, config validation."""

from __future__ import annotations

import gymnasium as gym
import jax
import numpy as np
import pytest

from cimppo_jax.gym import envs as genvs
from cimppo_jax.gym.trainer import GymTrainConfig, GymTrainer
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.agent import make_network
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.ppo.rows import sub_env_seeds
from cimppo_jax.ppo.update import Transition, make_update

TIME_LIMIT = 5
TERMINAL_STEP = 3


class CountEnv(gym.Env):
    """obs = [k, e]: step k of this sub-env's e-th episode (k = 0 after a reset).

    The reward of the step that moves k to k + 1 is ``10 e + k + 1``. Odd episodes terminate
    at k = 3; even ones run into the time limit (5 steps, a truncation).
    """

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._episode = -1
        self._k = 0

    def _obs(self):
        return np.array([self._k, self._episode], np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._episode += 1
        self._k = 0
        return self._obs(), {}

    def step(self, action):
        assert -1.0 <= float(action[0]) <= 1.0
        self._k += 1
        reward = 10.0 * self._episode + self._k
        terminated = self._episode % 2 == 1 and self._k == TERMINAL_STEP
        return self._obs(), reward, terminated, False, {}


gym.register("CountTest-v0", entry_point=CountEnv, max_episode_steps=TIME_LIMIT)

SMALL_PPO = PPOConfig(
    num_epochs=1, num_minibatches=2, network=NetworkConfig(actor_widths=(8,), critic_widths=(8,))
)


KL = Hyperparams(penalty=PenaltyConfig(penalty="kl"))


def count_config(**kw):
    base = dict(
        env="CountTest-v0", num_envs=2, unroll_length=16, total_steps=64, ppo=SMALL_PPO, hparams=KL
    )
    return GymTrainConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def count_rollouts():
    trainer = GymTrainer(count_config(), seeds=[0, 1])
    state = trainer.init_state()
    batches, updates = [], []
    for _ in range(3):
        state, batch, episodes = trainer.collect(state)
        batches.append(jax_free_copy(batch))
        new_state, metrics = trainer.update(state, batch, episodes)
        updates.append((state, new_state, metrics))
        state = new_state
    completed = list(trainer.completed)
    trainer.close()
    return batches, completed, updates


def jax_free_copy(batch):
    return {
        k: np.array(getattr(batch, k))
        for k in ("obs", "action", "reward", "terminated", "truncated", "next_obs")
    }


def test_transitions_are_real_steps(count_rollouts):
    batches, _, _ = count_rollouts
    for b in batches:
        k, e = b["obs"][..., 0], b["obs"][..., 1]
        nk, ne = b["next_obs"][..., 0], b["next_obs"][..., 1]
        # Every transition is one real step of one episode: no dummy reset transitions,
        # whose obs would be a final state and next_obs a reset state (k = 0).
        np.testing.assert_array_equal(nk, k + 1)
        np.testing.assert_array_equal(ne, e)
        np.testing.assert_array_equal(b["reward"], 10 * e + k + 1)
        odd = e % 2 == 1
        np.testing.assert_array_equal(b["terminated"], odd & (nk == TERMINAL_STEP))
        np.testing.assert_array_equal(b["truncated"], ~odd & (nk == TIME_LIMIT))
        assert not np.any(b["terminated"] * b["truncated"])
        # Actions are the unclipped Gaussian samples (the env saw them clipped).
        assert np.abs(b["action"]).max() > 0


def test_next_rollout_starts_after_reset(count_rollouts):
    batches, _, _ = count_rollouts
    obs = np.concatenate([b["obs"] for b in batches])
    nxt = np.concatenate([b["next_obs"] for b in batches])
    done = np.concatenate([np.maximum(b["terminated"], b["truncated"]) for b in batches])
    # Continuity across steps and rollouts: obs[t+1] is next_obs[t], or a reset state.
    cont = done[:-1] == 0
    np.testing.assert_array_equal(obs[1:][cont], nxt[:-1][cont])
    after = obs[1:][~cont]
    np.testing.assert_array_equal(after[:, 0], 0)
    np.testing.assert_array_equal(after[:, 1], nxt[:-1][~cont][:, 1] + 1)
    np.testing.assert_array_equal(obs[0], np.zeros((4, 2)))  # all four sub-envs start fresh


def test_episode_bookkeeping(count_rollouts):
    _, completed, _ = count_rollouts
    # 48 steps per sub-env: episodes of 5, 3, 5, 3, ... steps; 8 steps per pair -> 12 episodes
    for seed_index in (0, 1):
        eps = [(r, n) for s, r, n, _ in completed if s == seed_index]
        expected = []
        for e in range(len(eps)):
            n = TIME_LIMIT if e % 2 == 0 else TERMINAL_STEP
            expected.append((sum(10.0 * e + j for j in range(1, n + 1)), n))
        assert len(eps) == 2 * 12  # two sub-envs per seed
        # interleaved between the seed's two sub-envs; each sub-env follows the pattern
        assert sorted(eps) == sorted(expected[: len(eps) // 2] * 2)
    assert completed[0][1:3] == (15.0, 5)


def test_host_update_is_the_shared_update(count_rollouts):
    """The host's seed-vmapped update = ``make_update`` called on each seed's own batch."""
    batches, _, updates = count_rollouts
    config = count_config()
    update = jax.jit(make_update(make_network(config.ppo, 1), config.ppo))
    state, new_state, metrics = updates[1]
    for s in (0, 1):  # sub-envs 2s, 2s + 1 belong to seed s
        batch = Transition(**{k: v[:, 2 * s : 2 * s + 2] for k, v in batches[1].items()})
        one = jax.tree.map(lambda x, s=s: x[s], state.learner)
        want, want_metrics = update(one, batch, config.hparams)
        for got, exp in zip(jax.tree.leaves(new_state.learner), jax.tree.leaves(want), strict=True):
            np.testing.assert_allclose(np.asarray(got)[s], np.asarray(exp), rtol=2e-5, atol=1e-6)
        np.testing.assert_allclose(metrics["beta"][s], want_metrics["beta"], rtol=1e-6)
        assert float(want_metrics["beta"]) != config.hparams.penalty.init_beta  # KL adapted


def test_autoreset_mode_checked():
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("CountTest-v0")])
    with pytest.raises(ValueError, match="SAME_STEP"):
        genvs.check_autoreset(envs)
    genvs.check_autoreset(genvs.make_vector_env("CountTest-v0", 1))


def test_paper_ids_mapped_with_notice():
    notices = []
    assert genvs.resolve_env("Pendulum-v0", notices.append) == "Pendulum-v1"
    assert genvs.resolve_env("LunarLanderContinuous-v2", notices.append) == (
        "LunarLanderContinuous-v3"
    )
    assert len(notices) == 2 and all("\n" not in n for n in notices)
    assert "Pendulum-v1" in notices[0] and "continuous=True" in notices[1]
    assert genvs.resolve_env("BipedalWalker-v3", notices.append) == "BipedalWalker-v3"
    assert len(notices) == 2  # no notice when the id is current
    assert genvs.expand_envs(["paper"], None) == list(genvs.PAPER_TASKS)
    assert genvs.expand_envs(["Pendulum-v0", "paper"], None)[0] == "Pendulum-v1"
    assert len(genvs.expand_envs(["Pendulum-v0", "paper"], None)) == 4
    with pytest.raises(ValueError, match="valid choices"):
        genvs.resolve_env("Pendulum-v9")
    assert genvs.paper_kernel("Pendulum-v0") == "triangular"
    assert genvs.paper_kernel("LunarLanderContinuous-v3") == "triangular"
    assert genvs.paper_kernel("BipedalWalker-v3") == "biweight"
    assert genvs.paper_kernel("BipedalWalkerHardcore-v3") == "biweight"


@pytest.mark.parametrize("name", genvs.PAPER_TASKS)
def test_paper_task_dims(name):
    task = genvs.TASKS[name]
    spec = genvs.env_spec(name)
    assert (spec.obs_size, spec.action_dim) == (task.obs_size, task.action_dim)  # Table II
    env = genvs.make_env(name)
    assert env.unwrapped.__class__.__name__ in {"PendulumEnv", "LunarLander", "BipedalWalker"}
    assert getattr(env.unwrapped, "continuous", True) is True
    assert getattr(env.unwrapped, "hardcore", False) == ("Hardcore" in name)
    # The time limit is the one Gymnasium registers under the task's own id (Hardcore:
    # 2000, not BipedalWalker's 1600), also in the vector env the trainer steps.
    assert env.spec.max_episode_steps == gym.spec(name).max_episode_steps
    env.close()
    envs = genvs.make_vector_env(name, 1, "sync")
    assert envs.get_attr("spec")[0].max_episode_steps == gym.spec(name).max_episode_steps
    envs.close()


def test_async_matches_sync():
    """Worker-process envs give the same steps, episode ends and final observations."""
    seeds = sub_env_seeds([7], 2)
    out = []
    for vector in ("sync", "async"):
        envs = genvs.make_vector_env("Pendulum-v0", 2, vector, max_episode_steps=3)
        genvs.check_autoreset(envs)
        obs, _ = envs.reset(seed=seeds)
        steps = [obs.copy()]
        for t in range(4):
            action = np.full((2, 1), 0.5 * t - 1, np.float32)
            nxt, reward, term, trunc, infos = envs.step(action)
            steps += [genvs.true_next_obs(nxt, term, trunc, infos), nxt.copy(), reward, trunc]
        envs.close()
        out.append(steps)
    for a, b in zip(*out, strict=True):
        np.testing.assert_array_equal(a, b)
    true_next, returned, _, truncated = out[0][1 + 4 * 2 : 1 + 4 * 3]  # the third step
    np.testing.assert_array_equal(truncated, [True, True])  # the 3-step time limit
    assert not np.array_equal(true_next, returned)  # final obs kept, not the reset obs


def test_action_rescaling():
    low, high = np.array([-2.0]), np.array([2.0])
    np.testing.assert_allclose(
        genvs.to_env_action(np.array([-5, -1, 0, 0.5, 3.0]), low, high), [-2, -2, 0, 1, 2]
    )


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(env="NoSuchEnv-v0"), "invalid env 'NoSuchEnv-v0'"),
        (dict(num_envs=0), "num_envs must be a positive int, got 0"),
        (dict(unroll_length=2.5), "unroll_length must be a positive int"),
        (dict(total_steps=10), "less than one update"),
        (dict(vector="threads"), "invalid vector 'threads'; valid choices are"),
        (dict(ppo=PPOConfig(num_minibatches=3)), "num_minibatches=3 does not divide"),
        (dict(max_episode_steps=0), "max_episode_steps must be a positive int"),
        (dict(ppo={}), "ppo must be a PPOConfig"),
    ],
)
def test_config_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        count_config(**kw)


def test_config_resolves_paper_id():
    config = GymTrainConfig(
        env="Pendulum-v0",
        num_envs=1,
        unroll_length=8,
        total_steps=8,
        ppo=PPOConfig(num_minibatches=1),
    )
    assert config.env == "Pendulum-v1"
    assert config.num_updates == 1
    with pytest.raises(ValueError, match="invalid penalty"):
        Hyperparams(penalty=PenaltyConfig(penalty="ppo"))
