"""Fused PPO on envpool: the C++ envs stepped inside the jitted rollout, GAE and the update.

One compiled program per chunk of updates, as on Brax: a ``lax.scan`` over the unroll
whose body acts (the policy vmapped over rows) and steps envpool through its XLA
interface (``step(handle, action)``, a custom call with a side effect, ordered by the
handle it threads through the scan), then ``jax.vmap`` of the shared
:func:`~cimppo_jax.ppo.update.make_update` over the rows. Seeds and grid points are rows
of ONE pool of ``rows x num_envs`` envs (row-major), so a sweep cell is one program.

envpool resets an env one step after its episode ends (:mod:`cimppo_jax.envpool.envs`):
that step is marked ``valid = 0`` in the :class:`~cimppo_jax.ppo.update.Transition` and
weighs nothing in the update; it adds nothing to the episode returns and lengths. GAE (eq.
4, 7) cuts the trace at the episode's last step, whose ``next_obs`` is the true final
observation envpool returned there, so a truncation bootstraps from it.

An env pool is live C++ state: it is not part of :class:`EnvpoolTrainState` (what a
checkpoint holds) but of :class:`EnvCarry`, held by the runner next to it.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from flax import struct

from cimppo_jax.compat import training_jit
from cimppo_jax.envpool.envs import check_env, is_reset_step, require_envpool, to_env_action
from cimppo_jax.ppo.agent import act, apply_agent, make_network
from cimppo_jax.ppo.config import PPOConfig, RolloutConfig
from cimppo_jax.ppo.rows import map_rows
from cimppo_jax.ppo.update import LearnerState, Transition, init_learner, make_update


@struct.dataclass
class EnvpoolTrainConfig(RolloutConfig):
    """One training run on an envpool task (per seed; seeds are given to the runner).

    The fields of :class:`~cimppo_jax.gym.trainer.GymTrainConfig` without the host's
    vector mode: :class:`~cimppo_jax.ppo.config.RolloutConfig`'s rollout shape,
    budget, evaluation size, time limit, :class:`PPOConfig` and traced ``hparams`` (with the
    host adapter's smaller defaults), and the task. ``steps_per_update`` counts envpool
    steps, its delayed reset steps included (one per episode: 1 in 201 on Pendulum-v1).
    Validated at construction; envpool must be installed.

    Attributes:
      env: one of :data:`cimppo_jax.envpool.envs.TASKS` (the paper's four tasks).
    """

    num_envs: int = struct.field(pytree_node=False, default=4)
    unroll_length: int = struct.field(pytree_node=False, default=256)
    total_steps: int = struct.field(pytree_node=False, default=100_000)
    num_eval_episodes: int = struct.field(pytree_node=False, default=10)
    env: str = struct.field(pytree_node=False, default="Pendulum-v1")

    def __post_init__(self):
        require_envpool()  # the one-line fix, before anything else is checked or built
        check_env(self.env)
        super().__post_init__()


def envpool_config(config, **overrides) -> EnvpoolTrainConfig:
    """An :class:`EnvpoolTrainConfig` with the rollout fields and ``env`` of ``config``.

    ``config`` is any config with those fields, e.g. a preset's
    :class:`~cimppo_jax.gym.trainer.GymTrainConfig` (``gym.presets.make_config``): the
    same preset on this backend. ``overrides`` replace fields.
    """
    names = [f.name for f in dataclasses.fields(EnvpoolTrainConfig)]
    fields = {n: getattr(config, n) for n in names if hasattr(config, n)}
    return EnvpoolTrainConfig(**{**fields, **overrides})


@struct.dataclass
class EnvpoolTrainState:
    """The rows' learners and episode counts (leading axis ``R``): what a checkpoint holds."""

    learner: LearnerState
    episodes: jax.Array


@struct.dataclass
class EnvCarry:
    """The live pool's side of a run (not checkpointed): ``R x E`` envs, row-major.

    Attributes:
      handle: envpool's XLA handle (threads the order of the custom calls).
      obs: the current observations ``[R x E, obs_size]``.
      episode_return, episode_length: of the episodes in progress, ``[R x E]``.
    """

    handle: jax.Array
    obs: jax.Array
    episode_return: jax.Array
    episode_length: jax.Array


def init_carry(handle, obs) -> EnvCarry:
    """The carry of a freshly reset pool (``obs``: what its first ``recv`` returned)."""
    obs = jnp.asarray(obs, jnp.float32)
    zeros = jnp.zeros(obs.shape[:1], jnp.float32)
    return EnvCarry(jnp.asarray(handle), obs, zeros, zeros)


@functools.cache
def compiled_init(ppo: PPOConfig, action_dim: int, obs_size: int, stacked: bool):
    """``init(hparams, keys, num_envs, num_updates) -> EnvpoolTrainState``, rows stacked.

    One program that initialises the rows one after another (:func:`map_rows`), so that
    no QR of the orthogonal init has a batch: on jax 0.10.2's CPU runtime the
    seed-vmapped init (BipedalWalker-v3, 5 seeds) deadlocks in jaxlib's batched LAPACK QR,
    whose pieces wait for the intra-op pool threads that run them (docs/RELIABILITY.md,
    "What hangs XLA's CPU runtime").
    """
    network = make_network(ppo, action_dim)

    @functools.partial(jax.jit, static_argnums=(2, 3))
    def init(hparams, keys, num_envs, num_updates):
        def one(key, hp):
            learner = init_learner(
                network, ppo, hp, obs_size, key, num_envs=num_envs, num_updates=num_updates
            )
            return EnvpoolTrainState(learner, jnp.zeros((), jnp.int32))

        return map_rows(one, keys, hparams, stacked)

    return init


@functools.cache
def compiled_mean_policy(ppo: PPOConfig, action_dim: int, low: tuple, high: tuple):
    """``policy(params [R], obs [R x N, d]) -> env actions [R x N, a]``: the mean action."""
    network = make_network(ppo, action_dim)

    @jax.jit
    def policy(params, obs):
        rows = jax.tree.leaves(params)[0].shape[0]
        obs = obs.reshape((rows, -1, obs.shape[-1]))
        one = lambda p, o: act(network, p, o, None, ppo.normalize_obs, deterministic=True)[0]
        action = jax.vmap(one)(params, obs)
        return to_env_action(action, low, high).reshape((-1, action_dim))

    return policy


def make_rollout(config: EnvpoolTrainConfig, step, spec, num_rows: int):
    """``rollout(params [R], keys [R], carry) -> (carry, batch, stats)``: ``unroll_length``
    pool steps. ``batch`` is the :class:`Transition` ``[T, R, E]``; ``stats`` the per-row
    sums ``(returns, lengths, count)`` ``[T, R]`` of the episodes that ended at each step.

    ``step`` is the pool's XLA ``step(handle, action)``; ``spec`` its
    :class:`~cimppo_jax.envpool.envs.PoolSpec`.
    """
    ppo, rows, e = config.ppo, num_rows, config.num_envs
    network = make_network(ppo, spec.action_dim)
    # Per step only the actor's Gaussian is computed (XLA drops the unused critic) and the
    # noise is drawn for the whole unroll at once: a step is then little more than
    # envpool's own. The update recomputes log-probs and values in one batched pass.
    act_rows = jax.vmap(lambda p, o: apply_agent(network, p, o, ppo.normalize_obs)[:2])
    by_row = lambda x: x.reshape((rows, e) + x.shape[1:])

    def env_step(carry, noise):
        env, params = carry
        obs = by_row(env.obs)
        mean, std = act_rows(params, obs)
        action = mean + std * noise
        env_action = to_env_action(action, spec.action_low, spec.action_high)
        handle, (next_obs, reward, terminated, truncated, info) = step(
            env.handle, env_action.reshape((rows * e, -1))
        )
        next_obs = next_obs.astype(jnp.float32)
        reward = reward.astype(jnp.float32)
        valid = 1.0 - is_reset_step(info).astype(jnp.float32)
        done = jnp.logical_or(terminated, truncated).astype(jnp.float32)
        transition = Transition(
            obs=obs,
            action=action,
            reward=by_row(reward),
            terminated=by_row(terminated.astype(jnp.float32)),
            truncated=by_row(truncated.astype(jnp.float32)),
            next_obs=by_row(next_obs),  # the true final obs where an episode ended
            valid=by_row(valid),
        )
        ep_ret = env.episode_return + valid * reward
        ep_len = env.episode_length + valid
        stats = (by_row(done * ep_ret).sum(1), by_row(done * ep_len).sum(1), by_row(done).sum(1))
        env = EnvCarry(handle, next_obs, ep_ret * (1.0 - done), ep_len * (1.0 - done))
        return (env, params), (transition, stats)

    def rollout(params, keys, carry: EnvCarry):
        shape = (config.unroll_length, e, spec.action_dim)
        noise = jax.vmap(lambda k: jax.random.normal(k, shape))(keys)  # [R, T, E, d]
        (carry, _), (batch, stats) = jax.lax.scan(
            env_step, (carry, params), jnp.moveaxis(noise, 1, 0)
        )
        return carry, batch, stats

    return rollout


def make_train_step(config: EnvpoolTrainConfig, step, spec, num_rows: int, stacked: bool):
    """``train_step(state, carry, hparams) -> (state, carry, metrics [R])``: one rollout
    (:func:`make_rollout`) and one shared update per row, vmapped over the rows."""
    network = make_network(config.ppo, spec.action_dim)
    update = jax.vmap(make_update(network, config.ppo), in_axes=(0, 0, 0 if stacked else None))
    rollout = make_rollout(config, step, spec, num_rows)

    def train_step(state: EnvpoolTrainState, carry: EnvCarry, hparams):
        learner = state.learner
        keys, rollout_keys = jnp.moveaxis(jax.vmap(jax.random.split)(learner.key), 1, 0)
        carry, batch, stats = rollout(learner.params, rollout_keys, carry)
        batch = jax.tree.map(lambda x: jnp.moveaxis(x, 1, 0), batch)  # [R, T, E, ...]
        ret_sum, len_sum, count = jax.tree.map(lambda x: x.sum(0), stats)
        learner, metrics = update(learner.replace(key=keys), batch, hparams)
        episodes = state.episodes + count.astype(jnp.int32)
        some = count > 0
        metrics["episode_return"] = jnp.where(some, ret_sum / jnp.maximum(count, 1), jnp.nan)
        metrics["episode_length"] = jnp.where(some, len_sum / jnp.maximum(count, 1), jnp.nan)
        metrics["episodes_ended"] = count.astype(jnp.int32)
        metrics["episodes"] = episodes
        metrics["step"] = learner.num_updates * config.steps_per_update
        return EnvpoolTrainState(learner, episodes), carry, metrics

    return train_step


def make_chunk(config: EnvpoolTrainConfig, step, spec, num_rows: int, stacked: bool):
    """``chunk_of(k)``: the jitted ``chunk(state, carry, hparams) -> (state, carry, metrics
    [R, k])``, ``k`` train steps in one ``lax.scan`` (cached per ``k``)."""
    train_step = make_train_step(config, step, spec, num_rows, stacked)

    @functools.cache
    def chunk_of(length):
        def chunk(state, carry, hparams):
            def body(c, _):
                s, env = c
                s, env, metrics = train_step(s, env, hparams)
                return (s, env), metrics

            (state, carry), metrics = jax.lax.scan(body, (state, carry), None, length=length)
            return state, carry, jax.tree.map(lambda x: jnp.moveaxis(x, 0, 1), metrics)

        return training_jit(chunk)

    return chunk_of
