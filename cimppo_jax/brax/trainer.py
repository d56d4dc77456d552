"""Fused PPO on Brax: env stepping (vmapped), rollout, GAE and the update in one jit.

``train(config, key)`` is a whole training run as one pure function of an RNG key
(PureJaxRL style): ``jax.jit(train)`` compiles it end to end, ``jax.vmap(train,
in_axes=(None, 0))`` runs several seeds in one program, and because the traced
hyper-parameters are pytree leaves of :class:`TrainConfig`, ``jax.vmap(train)`` over a
stacked config sweeps them. :func:`make_train_step` exposes the jitted step that the
runner (:mod:`cimppo_jax.brax.runner`) calls in chunks.
"""

from __future__ import annotations

import contextlib
import functools
import io

import jax
import jax.numpy as jnp
from flax import struct

# MuJoCo's MJX (imported by Brax) prints "Failed to import warp" twice when the optional
# NVIDIA Warp package is absent, which it always is on a CPU: keep that off the output.
with contextlib.redirect_stdout(io.StringIO()):
    from brax import envs
    from brax.envs.base import Wrapper
    from brax.envs.wrappers.training import EpisodeWrapper

from cimppo_jax.brax import playground
from cimppo_jax.brax.blocking import blocked_vmap, default_env_block
from cimppo_jax.brax.mesh import process_local_env
from cimppo_jax.compat import check_brax_backend
from cimppo_jax.ppo.agent import act, apply_agent, make_network, sample_action
from cimppo_jax.ppo.bootstrap import max_truncations, next_values
from cimppo_jax.ppo.config import Hyperparams, RolloutConfig
from cimppo_jax.ppo.update import LearnerState, Transition, init_learner, make_update
from cimppo_jax.validation import check_choice, check_positive_int

PHYSICS_BACKENDS = ("generalized", "positional", "spring", "mjx")


def brax_env_names():
    """Names ``brax.envs.get_environment`` accepts."""
    return sorted(envs._envs)  # brax keeps its registry private; there is no public list


def is_playground_env(name: str) -> bool:
    """Whether ``name`` selects a MuJoCo Playground env (:mod:`cimppo_jax.brax.playground`:
    its registry's names, or ``playground:<name>``), not a Brax env."""
    return playground.names_playground(name, brax_env_names())


def check_env(env: str, backend: str) -> None:
    """``env`` is a Brax env, or a Playground env on ``backend="mjx"`` (with the extra
    installed); else a one-line ``ValueError``."""
    if not is_playground_env(env):
        check_choice("env", env, brax_env_names())
        return
    playground.check_name(env)  # without the extra: the install command
    if backend != "mjx":
        raise ValueError(
            f"Playground env {env!r} runs on MJX: backend 'mjx' (--brax-backend mjx), "
            f"not {backend!r}"
        )


class BlockedVmapWrapper(Wrapper):
    """Brax's ``VmapWrapper`` stepping its batch in blocks of at most ``rows`` rows.

    See :mod:`cimppo_jax.brax.blocking`: seeds or grid points vmapped around the trainer
    count toward a block's rows; ``rows == 0`` is ``VmapWrapper`` itself.
    """

    def __init__(self, env, rows: int):
        super().__init__(env)
        self.rows = rows
        self._reset = blocked_vmap(env.reset, rows)
        self._step = blocked_vmap(env.step, rows)

    def reset(self, rng):
        return self._reset(rng)

    def step(self, state, action):
        return self._step(state, action)


class AutoResetKeepFinalObs(Wrapper):
    """Brax's auto-reset (to each env's first state) that keeps the true final observation.

    Brax's own ``AutoResetWrapper`` overwrites ``obs`` with the reset observation, so a
    time-limit bootstrap would use the wrong state. This one stores the observation the
    step produced in ``info["final_obs"]`` before resetting.
    """

    def reset(self, rng):
        state = self.env.reset(rng)
        state.info["first_pipeline_state"] = state.pipeline_state
        state.info["first_obs"] = state.obs
        state.info["final_obs"] = state.obs
        return state

    def step(self, state, action):
        steps = jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"])
        state.info.update(steps=steps)
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        done = state.done

        def where_done(first, current):
            d = jnp.reshape(done, done.shape + (1,) * (current.ndim - done.ndim))
            return jnp.where(d, first, current)

        state.info["final_obs"] = state.obs
        pipeline_state = jax.tree.map(
            where_done, state.info["first_pipeline_state"], state.pipeline_state
        )
        obs = where_done(state.info["first_obs"], state.obs)
        return state.replace(pipeline_state=pipeline_state, obs=obs)


#: The time limit of a Brax env when ``max_episode_steps`` is None (Brax envs have none).
BRAX_EPISODE_LENGTH = 1000


@struct.dataclass
class TrainConfig(RolloutConfig):
    """One training run on a Brax environment.

    The rollout shape, budget, evaluation size, :class:`PPOConfig` and traced ``hparams``
    are :class:`~cimppo_jax.ppo.config.RolloutConfig`'s (shared with the Gymnasium
    adapter); this adds the Brax env. Static fields are compiled in; ``hparams`` is a
    pytree of traced numbers. Validated at construction, before anything compiles.

    Attributes:
      env: a Brax environment name (see :func:`brax_env_names`), or a MuJoCo Playground
        env's (:func:`is_playground_env`).
      backend: Brax physics backend (``"mjx"`` for a Playground env).
      action_repeat: env steps per policy step (``steps_per_update`` counts env steps).
      env_block: the most env rows one vmapped physics call steps (seeds and grid points
        vmapped around the trainer included; :mod:`cimppo_jax.brax.blocking`). ``None``:
        the measured size for the platform, env and backend
        (:func:`~cimppo_jax.brax.blocking.default_env_block`); ``0``: never blocked. The
        numbers do not depend on it beyond float rounding.
    """

    env: str = struct.field(pytree_node=False, default="inverted_pendulum")
    backend: str = struct.field(pytree_node=False, default="generalized")
    action_repeat: int = struct.field(pytree_node=False, default=1)
    env_block: int | None = struct.field(pytree_node=False, default=None)

    _steps_per_update_text = "num_envs x unroll_length x action_repeat"

    def __post_init__(self):
        check_choice("backend", self.backend, PHYSICS_BACKENDS)
        check_env(self.env, self.backend)
        check_brax_backend(self.backend)  # a known break of the installed versions, said first
        check_positive_int("action_repeat", self.action_repeat)
        if self.env_block is not None and (
            not isinstance(self.env_block, int)
            or isinstance(self.env_block, bool)
            or self.env_block < 0
        ):
            raise ValueError(
                f"invalid env_block {self.env_block!r}; valid choices are None (the measured "
                "default), 0 (unblocked) or a positive number of rows"
            )
        super().__post_init__()

    @property
    def episode_length(self) -> int:
        """The time limit in env steps (``max_episode_steps`` or Brax's default 1000)."""
        return self.max_episode_steps or BRAX_EPISODE_LENGTH

    @property
    def steps_per_update(self) -> int:
        return self.num_envs * self.unroll_length * self.action_repeat

    @property
    def env_block_rows(self) -> int:
        """``env_block`` resolved: rows per physics call on this platform (0: unblocked)."""
        if self.env_block is None:
            return default_env_block(self.env, self.backend)
        return self.env_block


@struct.dataclass
class TrainState:
    """The complete state of a fused training run (what a checkpoint holds)."""

    learner: LearnerState
    env_state: envs.State
    episode_return: jax.Array
    episode_length: jax.Array
    env_steps: jax.Array
    episodes: jax.Array


def _load_env(name: str, backend: str):
    # Envs are cached and may first be built inside a jit trace: their arrays must be
    # concrete constants, not tracers of that trace, and on this process's devices.
    with jax.ensure_compile_time_eval():
        if is_playground_env(name):
            return playground.load_env(name)
        return process_local_env(envs.get_environment(name, backend=backend))


@functools.cache
def make_env(name: str, backend: str, episode_length: int, action_repeat: int, env_block: int = 0):
    """The training env: vmapped (in blocks of ``env_block`` rows), with time limit and
    auto-reset keeping the final obs."""
    env = _load_env(name, backend)
    vmapped = BlockedVmapWrapper(env, env_block)
    return AutoResetKeepFinalObs(EpisodeWrapper(vmapped, episode_length, action_repeat))


@functools.cache
def make_eval_env(
    name: str, backend: str, episode_length: int, action_repeat: int, env_block: int = 0
):
    """The evaluation env: vmapped (in blocks of ``env_block`` rows), with time limit, no
    auto-reset."""
    env = _load_env(name, backend)
    return EpisodeWrapper(BlockedVmapWrapper(env, env_block), episode_length, action_repeat)


def observation_size(env) -> int:
    """The length of ``env``'s observation, from the shapes of a reset, not its values.

    Brax's own ``env.observation_size`` runs a reset eagerly: outside a jit trace that is
    hundreds of one-op programs compiled one by one (about 10 s of CPU on MJX
    ``inverted_pendulum``), and a multi-process job puts MJX's data on ``jax.devices()[0]``,
    another process's device. ``jax.eval_shape`` traces the reset once and runs nothing."""
    reset = jax.eval_shape(lambda: env.unwrapped.reset(jax.random.PRNGKey(0)))
    return int(reset.obs.shape[-1])


def env_args(config: TrainConfig) -> tuple:
    """The arguments of :func:`make_env` and :func:`make_eval_env` for ``config``."""
    return (
        config.env,
        config.backend,
        config.episode_length,
        config.action_repeat,
        config.env_block_rows,
    )


def _network(config: TrainConfig):
    env = make_env(*env_args(config))
    return env, make_network(config.ppo, env.action_size)


def init_train_state(config: TrainConfig, key) -> TrainState:
    """Resets ``num_envs`` envs and initialises the learner from ``key``."""
    env, network = _network(config)
    key, env_key, learner_key = jax.random.split(key, 3)
    env_state = env.reset(jax.random.split(env_key, config.num_envs))
    learner = init_learner(
        network,
        config.ppo,
        config.hparams,
        observation_size(env),
        learner_key,
        num_envs=config.num_envs,
        num_updates=config.num_updates,
    )
    zeros = jnp.zeros(config.num_envs)
    count = jnp.zeros((), jnp.int32)
    return TrainState(learner, env_state, zeros, zeros, count, count)


def make_rollout(config: TrainConfig):
    """``rollout(state) -> (state, transitions, episode_stats)``: ``unroll_length`` steps."""
    env, network = _network(config)
    norm = config.ppo.normalize_obs
    # EpisodeWrapper counts action_repeat env steps per step and cuts at episode_length.
    cuts_per_env = max_truncations(
        config.unroll_length, -(-config.episode_length // config.action_repeat)
    )

    def env_step(carry, _):
        env_state, ep_ret, ep_len, key, params = carry
        key, act_key = jax.random.split(key)
        obs = env_state.obs
        action, log_prob, mean, std, value = sample_action(network, params, obs, act_key, norm)
        next_state = env.step(env_state, jnp.clip(action, -1.0, 1.0))
        done = next_state.done
        truncated = next_state.info["truncation"]
        transition = Transition(
            obs=obs,
            action=action,
            reward=next_state.reward,
            terminated=done * (1.0 - truncated),
            truncated=truncated,
            next_obs=next_state.info["final_obs"],
            log_prob=log_prob,
            mean=mean,
            std=std,
            value=value,
        )
        ep_ret = ep_ret + next_state.reward
        ep_len = ep_len + config.action_repeat
        stats = (jnp.sum(done * ep_ret), jnp.sum(done * ep_len), jnp.sum(done))
        ep_ret, ep_len = ep_ret * (1.0 - done), ep_len * (1.0 - done)
        return (next_state, ep_ret, ep_len, key, params), (transition, stats)

    def rollout(state: TrainState):
        learner = state.learner
        key, rollout_key = jax.random.split(learner.key)
        carry = (
            state.env_state,
            state.episode_return,
            state.episode_length,
            rollout_key,
            learner.params,
        )
        (env_state, ep_ret, ep_len, _, _), (batch, stats) = jax.lax.scan(
            env_step, carry, None, length=config.unroll_length
        )
        batch = batch.replace(
            next_value=next_values(
                lambda obs: apply_agent(network, learner.params, obs, norm)[2],
                batch.value,
                batch.next_obs,
                batch.truncated,
                cuts_per_env,
            )
        )
        ret_sum, len_sum, count = jax.tree.map(jnp.sum, stats)
        episode_stats = {
            "episode_return": jnp.where(count > 0, ret_sum / jnp.maximum(count, 1), jnp.nan),
            "episode_length": jnp.where(count > 0, len_sum / jnp.maximum(count, 1), jnp.nan),
        }
        state = state.replace(
            learner=learner.replace(key=key),
            env_state=env_state,
            episode_return=ep_ret,
            episode_length=ep_len,
            env_steps=state.env_steps + config.steps_per_update,
            episodes=state.episodes + count.astype(jnp.int32),
        )
        return state, batch, episode_stats

    return rollout


def make_train_step(config: TrainConfig):
    """``train_step(state, hparams) -> (state, metrics)``: one rollout and one PPO update.

    The update is :func:`cimppo_jax.ppo.update.make_update`, the same function the
    Gymnasium host adapter calls.
    """
    _, network = _network(config)
    rollout = make_rollout(config)
    update = make_update(network, config.ppo)

    def train_step(state: TrainState, hparams: Hyperparams):
        state, batch, metrics = rollout(state)
        learner, update_metrics = update(state.learner, batch, hparams)
        metrics.update(update_metrics)
        metrics["step"] = state.env_steps
        metrics["episodes"] = state.episodes
        return state.replace(learner=learner), metrics

    return train_step


def train(config: TrainConfig, key):
    """A whole training run as one pure function: ``(final_state, metrics[num_updates])``.

    Jittable end to end (``jax.jit(train)``); vmappable over keys
    (``jax.vmap(train, in_axes=(None, 0))``) and over a stacked config whose ``hparams``
    leaves are arrays (``jax.vmap(train)``).
    """
    train_step = make_train_step(config)
    state = init_train_state(config, key)

    def body(state, _):
        return train_step(state, config.hparams)

    return jax.lax.scan(body, state, None, length=config.num_updates)


def make_evaluate(config: TrainConfig):
    """``evaluate(params, key) -> {"eval_return", "eval_length"}``: deterministic policy.

    Runs ``num_eval_episodes`` episodes (one env each) to their end (or the time limit)
    with the mean action.
    """
    env = make_eval_env(*env_args(config))
    network = make_network(config.ppo, env.action_size)
    norm = config.ppo.normalize_obs
    num_steps = -(-config.episode_length // config.action_repeat)

    def evaluate(params, key):
        state = env.reset(jax.random.split(key, config.num_eval_episodes))

        def step(carry, _):
            state, ret, length, alive = carry
            action, _ = act(network, params, state.obs, None, norm, deterministic=True)
            state = env.step(state, jnp.clip(action, -1.0, 1.0))
            ret = ret + alive * state.reward
            length = length + alive * config.action_repeat
            alive = alive * (1.0 - state.done)
            return (state, ret, length, alive), None

        zeros = jnp.zeros(config.num_eval_episodes)
        (_, ret, length, _), _ = jax.lax.scan(
            step, (state, zeros, zeros, jnp.ones_like(zeros)), None, length=num_steps
        )
        return {"eval_return": ret.mean(), "eval_length": length.mean()}

    return evaluate
