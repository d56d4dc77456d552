"""PPO on Gymnasium vector envs: a thin host loop around the shared jitted update.

The host steps ``S x E`` Gymnasium envs on the CPU (``S`` seeds, ``E`` envs each, one
vector env) and hands the collected ``[T, S x E]`` batch to one jitted call of
``jax.vmap(make_update(network, ppo), in_axes=(0, 0, None))``, the update the fused Brax
trainer uses, over the seed axis. Every learning computation (advantages, the PPO epochs,
observation and reward normalisation, learning-rate annealing) happens there.

A hyper-parameter grid (``GymTrainer(..., grid={name: values})``, see
:mod:`cimppo_jax.ppo.grid`) makes every grid point x seed one more row of that axis: the
hyper-parameters are stacked over the rows and vmapped too (``in_axes=(0, 0, 0)``), so the
points train in the same compiled program as the seeds.

Acting (``host_policy``): with ``"numpy"`` (the default) the rollout's Gaussian noise
``[T, S x E, d]`` is drawn in one jitted call from the act key, the parameters are copied
to the host once, and the actor runs in NumPy (:mod:`cimppo_jax.gym.numpy_policy`) at every env
step; the batch then carries the old policy's ``log_prob``, ``mean`` and ``std``, so the
update does not recompute them. A JAX dispatch costs more than stepping a few cheap envs,
so this keeps the loop on the host. With ``"jax"`` one jitted, seed-vmapped policy call
per env step acts, from the same noise (the same actions up to float32 rounding).

Episode boundaries are handled by ``SAME_STEP`` auto-reset (see :mod:`cimppo_jax.gym.envs`):
no dummy reset transitions, and ``next_obs`` is the true final observation, from which a
truncated episode bootstraps.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from cimppo_jax.compat import training_jit
from cimppo_jax.gym.envs import (
    VECTOR_MODES,
    check_autoreset,
    env_spec,
    make_vector_env,
    resolve_env,
    true_next_obs,
)
from cimppo_jax.gym.episodes import record_episode
from cimppo_jax.gym.numpy_policy import actor_forward, gaussian_log_prob, host_actor
from cimppo_jax.ppo.agent import act, apply_agent, make_network
from cimppo_jax.ppo.config import Hyperparams, PPOConfig, RolloutConfig
from cimppo_jax.ppo.rows import grid_rows, map_rows, seed_keys, sub_env_seeds
from cimppo_jax.ppo.update import LearnerState, Transition, init_learner, make_update
from cimppo_jax.validation import check_choice, check_positive_int

TRAIN_STREAM, EVAL_STREAM, VIDEO_STREAM = 0, 1, 2
HOST_POLICIES = ("numpy", "jax")


@struct.dataclass
class GymTrainConfig(RolloutConfig):
    """One training run on a Gymnasium task (per seed; seeds are given to the trainer).

    The rollout shape, budget, evaluation size, time limit, :class:`PPOConfig` and traced
    ``hparams`` are :class:`~cimppo_jax.ppo.config.RolloutConfig`'s (shared with the Brax
    trainer, with smaller defaults here); this adds the task and how the host steps it.
    Validated at construction.

    Attributes:
      env: a task name, a paper id or another registered Gymnasium id (see
        :func:`cimppo_jax.gym.envs.resolve_env`); stored as the resolved name.
      vector: a vector mode of :data:`cimppo_jax.gym.envs.VECTOR_MODES`
        (``"sync"``: one process, ``"async"``: worker processes).
    """

    # Defaults for a few host-stepped envs (RolloutConfig's are sized for Brax).
    num_envs: int = struct.field(pytree_node=False, default=4)
    unroll_length: int = struct.field(pytree_node=False, default=256)
    total_steps: int = struct.field(pytree_node=False, default=100_000)
    num_eval_episodes: int = struct.field(pytree_node=False, default=10)
    env: str = struct.field(pytree_node=False, default="Pendulum-v1")
    vector: str = struct.field(pytree_node=False, default="sync")

    def __post_init__(self):
        object.__setattr__(self, "env", resolve_env(self.env, notify=None))
        check_choice("vector", self.vector, tuple(VECTOR_MODES))
        super().__post_init__()


@struct.dataclass
class GymTrainState:
    """The device-side state of ``S`` seeds (leading axis ``S`` everywhere).

    This is what a checkpoint holds. The envs themselves live on the host and are not
    part of it: after a restore they restart with fresh episodes (see
    :meth:`GymTrainer.start_envs`).
    """

    learner: LearnerState
    act_key: jax.Array
    episodes: jax.Array


@functools.cache
def _compiled(ppo: PPOConfig, action_dim: int, low: tuple, high: tuple, stacked: bool = False):
    """Jitted functions shared by every trainer with the same static settings.

    ``stacked``: the hyper-parameters have a row axis too (a grid, see ppo/grid.py).
    """
    hp_axis = 0 if stacked else None
    network = make_network(ppo, action_dim)
    update = make_update(network, ppo)
    norm = ppo.normalize_obs
    low_a = np.asarray(low, np.float32)
    high_a = np.asarray(high, np.float32)

    def env_action(a):
        return low_a + (jnp.clip(a, -1.0, 1.0) + 1.0) * 0.5 * (high_a - low_a)

    @functools.partial(jax.jit, static_argnums=(1, 2))
    def rollout_noise(act_key, unroll_length, num_envs):
        """``[T, S x E, d]`` standard normals: step ``t`` of seed ``s`` from
        ``fold_in(act_key[s], t)``, the key the per-step policy draws from."""

        def one(key):
            steps = jnp.arange(unroll_length)
            draw = lambda t: jax.random.normal(jax.random.fold_in(key, t), (num_envs, action_dim))
            return jax.vmap(draw)(steps)

        noise = jnp.moveaxis(jax.vmap(one)(act_key), 0, 1)  # [T, S, E, d]
        return noise.reshape((unroll_length, -1, action_dim))

    @jax.jit
    def policy(params, obs, noise):
        """``[S x E, 2d]``: the action ``mean + std * noise`` and its env-space version."""
        num_seeds = jax.tree.leaves(params)[0].shape[0]
        obs = obs.reshape((num_seeds, -1, obs.shape[-1]))
        noise = noise.reshape(obs.shape[:2] + noise.shape[-1:])
        mean, std, _ = jax.vmap(lambda p, o: apply_agent(network, p, o, norm))(params, obs)
        action = mean + std * noise
        out = jnp.concatenate([action, env_action(action)], axis=-1)
        return out.reshape((-1, out.shape[-1]))

    @jax.jit
    def mean_policy(params, obs):
        """Deterministic env-space actions ``[S x N, d]`` for ``obs [S x N, obs_size]``."""
        num_seeds = jax.tree.leaves(params)[0].shape[0]
        obs = obs.reshape((num_seeds, -1, obs.shape[-1]))
        action, _ = jax.vmap(lambda p, o: act(network, p, o, None, norm, deterministic=True))(
            params, obs
        )
        return env_action(action).reshape((-1, action.shape[-1]))

    @training_jit
    def train_update(state: GymTrainState, batch: Transition, episodes, hparams: Hyperparams):
        num_seeds = state.act_key.shape[0]

        def per_seed(x):  # [T, S x E, ...] -> [S, T, E, ...]
            x = x.reshape((x.shape[0], num_seeds, -1) + x.shape[2:])
            return jnp.moveaxis(x, 1, 0)

        batch = jax.tree.map(per_seed, batch)
        learner, metrics = jax.vmap(update, in_axes=(0, 0, hp_axis))(state.learner, batch, hparams)
        act_key = jax.vmap(lambda k: jax.random.split(k)[0])(state.act_key)
        return GymTrainState(learner, act_key, state.episodes + episodes), metrics

    @functools.partial(training_jit, static_argnums=(2, 3, 4))
    def init(hparams, keys, obs_size, num_envs, num_updates):
        def one(key, hparams):
            learner_key, act_key = jax.random.split(key)
            learner = init_learner(
                network,
                ppo,
                hparams,
                obs_size,
                learner_key,
                num_envs=num_envs,
                num_updates=num_updates,
            )
            return GymTrainState(learner, act_key, jnp.zeros((), jnp.int32))

        return map_rows(one, keys, hparams, stacked)  # no batched QR (ppo/rows.py)

    return network, policy, mean_policy, train_update, init, rollout_noise


class GymTrainer:
    """Trains ``len(seeds)`` seeds of one :class:`GymTrainConfig` in this process.

    Usage::

        trainer = GymTrainer(config, seeds=[0, 1, 2])
        state = trainer.init_state()
        for _ in range(config.num_updates):
            state, metrics = trainer.train_step(state)   # metrics: numpy, one value per seed
        returns, lengths = trainer.evaluate(state.learner.params)
        trainer.close()

    Seeds are independent runs: each has its own parameters, optimiser, RNG stream and
    ``num_envs`` envs (seeded from the seed's value), so equal seeds give equal results.

    ``make_envs(num_envs) -> VectorEnv`` (optional) builds the training vector env of
    ``num_envs = len(seeds) x config.num_envs`` sub-envs, seed-major, instead of
    ``make_vector_env(config.env, num_envs, config.vector, config.max_episode_steps)``;
    it must auto-reset in ``SAME_STEP`` mode (see :mod:`cimppo_jax.gym.envs`).

    ``host_policy`` (one of :data:`HOST_POLICIES`) says how the rollout acts: ``"numpy"``
    runs the actor on the host, ``"jax"`` makes one jitted call per env step (see the module
    docstring). Both draw the same noise; the learning is the same up to float32 rounding.

    ``grid`` (optional, ``{name: values}`` over traced hyper-parameters, e.g.
    ``{"alpha": [0.1, 1, 10]}``) trains every grid point x seed as one more row, as
    :class:`~cimppo_jax.brax.runner.BraxBackend` does: ``seeds`` becomes the rows' seeds,
    point-major (``seeds * len(points)``); a row's envs and keys are its seed's (common
    random numbers across points), and every row's metrics carry the point's values as
    columns (:attr:`grid_columns`). ``points`` holds the grid points (``[{}]`` without one).
    """

    def __init__(
        self,
        config: GymTrainConfig,
        seeds: Sequence[int] = (0,),
        make_envs: Callable | None = None,
        host_policy: str = "numpy",
        grid=None,
    ):
        if not isinstance(config, GymTrainConfig):
            raise ValueError(f"config must be a GymTrainConfig, got {type(config).__name__}")
        check_choice("host_policy", host_policy, HOST_POLICIES)
        self.host_policy = host_policy
        self.config = config
        # Validated here (seeds, grid names, then values), before any env or program is built.
        rows = grid_rows(config.hparams, seeds, grid)
        self.points, self.seeds, self.grid_columns = rows.points, rows.seeds, rows.columns
        self._hparams = rows.hparams
        self.spec = env_spec(config.env, config.max_episode_steps)
        self._make_envs = make_envs or functools.partial(
            make_vector_env,
            config.env,
            vector=config.vector,
            max_episode_steps=config.max_episode_steps,
        )
        spec = self.spec
        fns = _compiled(
            config.ppo, spec.action_dim, spec.action_low, spec.action_high, rows.stacked
        )
        self.network, self._policy, self._mean_policy, self._update, self._init, self._noise = fns
        self.envs = None
        self._envs_at = None  # the update count at which the envs were (re)started
        n, d, a = self.num_seeds * config.num_envs, self.spec.obs_size, self.spec.action_dim
        t = config.unroll_length
        self._buf = Transition(
            obs=np.zeros((t, n, d), np.float32),
            action=np.zeros((t, n, a), np.float32),
            reward=np.zeros((t, n), np.float32),
            terminated=np.zeros((t, n), np.float32),
            truncated=np.zeros((t, n), np.float32),
            next_obs=np.zeros((t, n, d), np.float32),
        )
        if host_policy == "numpy":  # the acting policy's Gaussian, so the update skips it
            self._buf = self._buf.replace(
                log_prob=np.zeros((t, n), np.float32),
                mean=np.zeros((t, n, a), np.float32),
                std=np.zeros((t, n, a), np.float32),
            )
        self.completed = []  # (seed index, return, length, env step at its end), all episodes

    @property
    def num_seeds(self) -> int:
        return len(self.seeds)

    def init_state(self) -> GymTrainState:
        """Fresh learners for every seed (from ``PRNGKey(seed)``)."""
        c = self.config
        keys = seed_keys(self.seeds)
        return self._init(self._hparams, keys, self.spec.obs_size, c.num_envs, c.num_updates)

    def num_updates_done(self, state: GymTrainState) -> int:
        return int(np.asarray(state.learner.num_updates)[0])

    def start_envs(self, state: GymTrainState) -> GymTrainState:
        """(Re)creates the envs and resets them, seeded from the seeds and the update count.

        Called automatically by :meth:`collect` when the envs were not started at
        ``state``'s update count (a fresh run, or a resume from a checkpoint). Episodes in
        progress are dropped: a Box2D simulation cannot be saved, so a resumed run continues
        the learner exactly and restarts its envs with new episodes.
        """
        c = self.config
        if self.envs is None:
            self.envs = self._make_envs(self.num_seeds * c.num_envs)
            check_autoreset(self.envs)
        done = self.num_updates_done(state)
        obs, _ = self.envs.reset(seed=sub_env_seeds(self.seeds, c.num_envs, done, TRAIN_STREAM))
        self._obs = np.asarray(obs, np.float32).copy()
        n = self.num_seeds * c.num_envs
        self._ep_return = np.zeros(n)
        self._ep_length = np.zeros(n, np.int64)
        self._envs_at = done
        learner = state.learner
        return state.replace(learner=learner.replace(return_acc=jnp.zeros_like(learner.return_acc)))

    def collect(self, state: GymTrainState):
        """Steps the envs ``unroll_length`` times with the current policy.

        Returns ``(state, batch, episodes)``: the ``[T, S x E]`` :class:`Transition` (host
        buffers, reused by the next call) and per-seed episode statistics of the episodes
        that ended in this rollout.
        """
        c = self.config
        if self._envs_at != self.num_updates_done(state):
            state = self.start_envs(state)
        buf, envs, params = self._buf, self.envs, state.learner.params
        a, s_num = self.spec.action_dim, self.num_seeds
        noise = np.asarray(self._noise(state.act_key, c.unroll_length, c.num_envs))
        if self.host_policy == "numpy":
            # one seed: drop its axis, so every matmul is a plain 2-D one
            one = s_num == 1
            host = jax.tree.map(lambda x: x[0], params) if one else params
            actor = host_actor(host, c.ppo.network, c.ppo.normalize_obs)
            obs_shape = (c.num_envs, -1) if one else (s_num, c.num_envs, -1)
            low = np.asarray(self.spec.action_low, np.float32)
            half_range = 0.5 * (np.asarray(self.spec.action_high, np.float32) - low)
        env_step0 = self.num_updates_done(state) * c.steps_per_update
        rets = [[] for _ in self.seeds]
        lens = [[] for _ in self.seeds]
        obs = self._obs
        for t in range(c.unroll_length):
            buf.obs[t] = obs
            if self.host_policy == "numpy":
                mean, std = actor_forward(actor, obs.reshape(obs_shape))
                buf.mean[t], buf.std[t] = mean.reshape((-1, a)), std.reshape((-1, a))
                action = buf.mean[t] + buf.std[t] * noise[t]
                buf.action[t] = action
                env_action = low + (np.clip(action, -1.0, 1.0) + 1.0) * half_range
            else:
                out = np.asarray(self._policy(params, obs, noise[t]))
                buf.action[t] = out[:, :a]
                env_action = out[:, a:]
            next_obs, reward, terminated, truncated, infos = envs.step(env_action)
            buf.reward[t] = reward
            buf.terminated[t] = terminated
            buf.truncated[t] = truncated
            true_next_obs(next_obs, terminated, truncated, infos, out=buf.next_obs[t])
            self._ep_return += reward
            self._ep_length += 1
            done = np.flatnonzero(np.logical_or(terminated, truncated))
            for i in done:
                s = i // c.num_envs
                ret, length = float(self._ep_return[i]), int(self._ep_length[i])
                rets[s].append(ret)
                lens[s].append(length)
                self.completed.append((s, ret, length, env_step0 + (t + 1) * c.num_envs))
            self._ep_return[done] = 0.0
            self._ep_length[done] = 0
            obs = np.asarray(next_obs, np.float32).copy()
        self._obs = obs
        self._envs_at += 1
        if self.host_policy == "numpy":  # all steps at once: one vectorised call
            buf.log_prob[:] = gaussian_log_prob(buf.action, buf.mean, buf.std)
        nan = float("nan")
        episodes = {
            "episode_return": np.array([np.mean(r) if r else nan for r in rets]),
            "episode_length": np.array([np.mean(n) if n else nan for n in lens]),
            "episodes": np.array([len(r) for r in rets], np.int32),
        }
        return state, buf, episodes

    def update(self, state: GymTrainState, batch: Transition, episodes):
        """The shared PPO update, vmapped over seeds, on a collected batch."""
        return self._update(state, batch, episodes["episodes"], self._hparams)

    def train_step(self, state: GymTrainState):
        """One rollout and one update: ``(state, metrics)``, metrics as numpy ``[S]``.

        Besides the update's metrics: ``episode_return`` and ``episode_length`` (means over
        the episodes that ended in this rollout, NaN if none), ``episodes_ended`` (their
        number), ``episodes`` (episodes ended so far) and ``step`` (env steps so far), per
        seed, as the Brax trainer names them; with a grid, the swept fields' values.
        """
        state, batch, episodes = self.collect(state)
        state, metrics = self.update(state, batch, episodes)
        metrics = {k: np.asarray(v) for k, v in metrics.items()}
        metrics["episode_return"] = episodes["episode_return"]
        metrics["episode_length"] = episodes["episode_length"]
        metrics["episodes_ended"] = episodes["episodes"]
        metrics["episodes"] = np.asarray(state.episodes)
        steps = self.num_updates_done(state) * self.config.steps_per_update
        metrics["step"] = np.full(self.num_seeds, steps, np.int64)
        metrics.update(self.grid_columns)  # a column per swept field
        return state, metrics

    def evaluate(self, params, num_episodes: int | None = None, round_: int = 0):
        """Deterministic (mean-action) returns and lengths, ``[S, num_episodes]`` each.

        Each seed's policy plays ``num_episodes`` episodes (default
        ``config.num_eval_episodes``) to their end or time limit, on envs seeded from the
        seed and ``round_`` apart from the training envs.
        """
        c = self.config
        n = num_episodes or c.num_eval_episodes
        check_positive_int("num_episodes", n)
        envs = make_vector_env(c.env, self.num_seeds * n, "sync", c.max_episode_steps)
        try:
            obs, _ = envs.reset(seed=sub_env_seeds(self.seeds, n, round_, EVAL_STREAM))
            ret = np.zeros(self.num_seeds * n)
            length = np.zeros(self.num_seeds * n, np.int64)
            alive = np.ones(self.num_seeds * n, bool)
            while alive.any():
                action = np.asarray(self._mean_policy(params, np.asarray(obs, np.float32)))
                obs, reward, terminated, truncated, _ = envs.step(action)
                ret += alive * reward
                length += alive
                alive &= ~np.logical_or(terminated, truncated)
        finally:
            envs.close()
        return ret.reshape(self.num_seeds, n), length.reshape(self.num_seeds, n)

    def record_episode(
        self,
        params,
        path,
        seed_index: int = 0,
        fps: int = 30,
        every: int | None = None,
        max_frames: int = 300,
    ):
        """Saves one deterministic episode of seed ``seed_index`` as a GIF (or ``.mp4``).

        Renders with ``render_mode="rgb_array"``. GIFs are written with Pillow; other
        suffixes need ``imageio`` (``pip install cimppo-jax[video]``). ``every`` keeps one
        frame in ``every`` (default: enough to keep a full-length episode within
        ``max_frames``). Returns ``(path, episode return, episode length)``.
        """
        c = self.config
        one = jax.tree.map(lambda x: x[seed_index : seed_index + 1], params)
        seed = sub_env_seeds([self.seeds[seed_index]], 1, 0, VIDEO_STREAM)[0]
        ret, length = record_episode(
            c.env,
            lambda obs: np.asarray(self._mean_policy(one, obs[None]))[0],
            seed,
            path,
            c.max_episode_steps,
            fps=fps,
            every=every,
            max_frames=max_frames,
        )
        return path, ret, length

    def close(self):
        if self.envs is not None:
            self.envs.close()
            self.envs = None
            self._envs_at = None
