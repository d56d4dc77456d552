"""Runs the fused envpool trainer with the other runners' logging, checkpoints and resume.

:class:`EnvpoolBackend` hands :func:`~cimppo_jax.envpool.trainer.make_chunk` to the host
loop of :func:`cimppo_jax.runs.loop.run_loop` (progress, rows, periodic evaluation, atomic
checkpoints, resume, signals, the stop on a non-finite loss or parameter): ``advance`` is
``k`` rollouts and updates of every row in one compiled call, ``evaluate`` deterministic
mean-action episodes on a pool of its own.

Checkpoints hold :class:`~cimppo_jax.envpool.trainer.EnvpoolTrainState` (parameters,
optimiser, KL beta, RNG keys, observation and reward statistics, episode counts). The env
pool is not in it (its C++ envs cannot be saved), exactly as on the Gymnasium runner: a
resumed run continues every row's learner exactly from the checkpointed update and
restarts its envs with fresh episodes in a new pool, seeded from each row's seed and that
update. A new pool is a new compiled program (envpool's XLA calls name their pool), so
every (re)start compiles once.
"""

from __future__ import annotations

import numpy as np

from cimppo_jax.envpool.envs import make_pool, pool_spec, require_envpool
from cimppo_jax.envpool.trainer import (
    EnvpoolTrainConfig,
    compiled_init,
    compiled_mean_policy,
    init_carry,
    make_chunk,
)
from cimppo_jax.penalties.cim import frozen_hint
from cimppo_jax.policy import PolicySpec
from cimppo_jax.ppo.rows import (
    GUARDED_METRICS,
    PROGRESS_METRIC,
    default_ids,
    grid_rows,
    seed_keys,
    sub_env_seeds,
)
from cimppo_jax.runs.backend import BackendDefaults
from cimppo_jax.runs.configio import config_to_dict
from cimppo_jax.runs.loop import RunOptions, RunResult, run_loop

TRAIN_STREAM, EVAL_STREAM = 0, 1  # the Gymnasium runner's streams: the same env seeds


class EnvpoolBackend(BackendDefaults):
    """:class:`~cimppo_jax.runs.backend.Backend` of the fused envpool trainer.

    ``len(seeds)`` seeds (times the grid's points) are the rows of one pool of ``rows x
    config.num_envs`` envs and of one compiled program per chunk length. ``ids`` defaults
    to the config's env, penalty and kernel; ``num_threads``: envpool's worker threads
    (default: its own choice; the results do not depend on it).

    ``grid`` (optional, ``{name: values}`` over traced hyper-parameters): every grid point
    x seed is one more row (point-major, a row's keys and env seeds are its seed's, a
    column per swept field), as on the other backends; the points are in ``meta["grid"]``.
    """

    guarded_metrics = GUARDED_METRICS
    progress_metric = PROGRESS_METRIC

    def __init__(
        self, config: EnvpoolTrainConfig, seeds=(0,), ids=None, grid=None, num_threads=None
    ):
        require_envpool()
        if not isinstance(config, EnvpoolTrainConfig):
            raise ValueError(f"config must be an EnvpoolTrainConfig, got {type(config).__name__}")
        self.config = config
        rows = grid_rows(config.hparams, seeds, grid)  # validated before any pool is built
        self.points, self.seeds, self.grid_columns = rows.points, rows.seeds, rows.columns
        self._hparams, self._stacked = rows.hparams, rows.stacked
        self.ids = dict(ids) if ids else default_ids(config)
        self.num_updates = config.num_updates
        self.steps_per_update = config.steps_per_update
        self.meta = {"backend": "envpool", "config": config_to_dict(config)}
        self.frozen_hint = frozen_hint(config.hparams.penalty)
        if grid:
            self.meta["grid"] = self.points
        self.num_threads = num_threads
        self.spec = spec = pool_spec(config.env, config.max_episode_steps)
        self._init = compiled_init(config.ppo, spec.action_dim, spec.obs_size, rows.stacked)
        self._mean_policy = compiled_mean_policy(
            config.ppo, spec.action_dim, spec.action_low, spec.action_high
        )
        self.pool = self._carry = self._chunk_of = None
        self._envs_at = None  # the update count the pool's carry is at

    @property
    def num_rows(self) -> int:
        return len(self.seeds)

    def init_state(self):
        c = self.config
        return self._init(self._hparams, seed_keys(self.seeds), c.num_envs, c.num_updates)

    def updates_done(self, state) -> int:
        return int(np.asarray(state.learner.num_updates)[0])

    def start_envs(self, state):
        """A new pool, reset and seeded from the rows' seeds and ``state``'s update count;
        the chunk programs compiled for it. Episodes in progress are dropped."""
        c = self.config
        if self.pool is not None:
            self.pool.close()
        done = self.updates_done(state)
        seeds = sub_env_seeds(self.seeds, c.num_envs, done, TRAIN_STREAM)
        pool = make_pool(c.env, len(seeds), seeds, c.max_episode_steps, self.num_threads)
        pool.async_reset()
        obs = pool.recv()[0]  # the first batch, taken before the XLA steps start
        handle, _, _, step = pool.xla()
        self.pool, self._carry, self._envs_at = pool, init_carry(handle, obs), done
        self._chunk_of = make_chunk(c, step, self.spec, self.num_rows, self._stacked)
        learner = state.learner  # the reward normaliser's returns restart with the episodes
        return state.replace(learner=learner.replace(return_acc=learner.return_acc * 0))

    def advance(self, state, k):
        if self._envs_at != self.updates_done(state):
            state = self.start_envs(state)
        state, self._carry, metrics = self._chunk_of(k)(state, self._carry, self._hparams)
        self._envs_at += k
        metrics = {name: np.asarray(v) for name, v in metrics.items()}
        for name, values in self.grid_columns.items():  # a column per swept field
            metrics[name] = np.repeat(values[:, None], k, axis=1)
        return state, metrics

    def evaluate(self, state, update, num_episodes=None):
        """Deterministic returns and lengths, ``{"eval_return", "eval_length"}`` ``[R]``:
        each row's policy plays ``num_episodes`` (default ``config.num_eval_episodes``)
        episodes to their end, on envs seeded from its seed and ``update``."""
        returns, lengths = self.evaluate_episodes(state.learner.params, num_episodes, update)
        return {"eval_return": returns.mean(axis=1), "eval_length": lengths.mean(axis=1)}

    def evaluate_episodes(self, params, num_episodes=None, round_: int = 0):
        """``(returns, lengths)``, each ``[R, num_episodes]`` (see :meth:`evaluate`)."""
        c = self.config
        n = num_episodes or c.num_eval_episodes
        seeds = sub_env_seeds(self.seeds, n, round_, EVAL_STREAM)
        pool = make_pool(c.env, len(seeds), seeds, c.max_episode_steps, self.num_threads)
        try:
            obs, _ = pool.reset()
            ret = np.zeros(len(seeds))
            length = np.zeros(len(seeds), np.int64)
            alive = np.ones(len(seeds), bool)
            while alive.any():  # an env that ended is reset by envpool: no longer counted
                action = np.asarray(self._mean_policy(params, np.asarray(obs, np.float32)))
                obs, reward, terminated, truncated, _ = pool.step(action)
                ret += alive * reward
                length += alive
                alive &= ~np.logical_or(terminated, truncated)
        finally:
            pool.close()
        return ret.reshape(self.num_rows, n), length.reshape(self.num_rows, n)

    def params_of(self, state):
        return state.learner.params

    def policy_spec(self) -> PolicySpec:
        """What a policy file of this run needs besides the weights (:mod:`cimppo_jax.policy`)."""
        spec, ppo = self.spec, self.config.ppo
        return PolicySpec(
            ppo.network, ppo.normalize_obs, spec.obs_size, spec.action_low, spec.action_high
        )

    def close(self):
        if self.pool is not None:
            self.pool.close()
        self.pool = self._carry = self._chunk_of = self._envs_at = None


def run_envpool(
    config: EnvpoolTrainConfig,
    seeds=(0,),
    *,
    out_dir,
    ids=None,
    resume: bool = False,
    options: RunOptions | None = None,
    loggers=None,
    grid=None,
    num_threads: int | None = None,
) -> RunResult:
    """Trains ``len(seeds)`` seeds of ``config`` in one program, logging to ``out_dir``.

    Same interface and files as :func:`cimppo_jax.gym.runner.run_gym`: rows go to
    ``loggers`` (default ``out_dir/metrics.csv`` and ``metrics.jsonl``), checkpoints to
    ``out_dir/checkpoints/<env>_<penalty>_<kernel>``. ``grid`` and ``num_threads``: see
    :class:`EnvpoolBackend`.
    """
    backend = EnvpoolBackend(config, seeds, ids=ids, grid=grid, num_threads=num_threads)
    return run_loop(backend, out_dir=out_dir, resume=resume, options=options, loggers=loggers)
