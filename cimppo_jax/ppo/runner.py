"""Runs the fused Brax trainer from Python: seeds vmapped, in compiled chunks.

The training step is :func:`cimppo_jax.ppo.brax_trainer.make_train_step`;
:class:`BraxBackend` hands it to the host loop (progress, logging, evaluation, checkpoints,
resume) of :func:`cimppo_jax.runs.loop.run_loop`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from cimppo_jax.ppo.brax_trainer import (
    TrainConfig,
    init_train_state,
    make_evaluate,
    make_train_step,
)
from cimppo_jax.runs.loop import RunOptions, RunResult, run_loop

EVAL_KEY_SALT = 0x0E7A1

#: The PPO losses that must stay finite (episode statistics may legitimately be NaN: no
#: episode ended during the rollout).
GUARDED_METRICS = ("policy_loss", "value_loss", "entropy", "approx_kl")
#: Shown on the progress bar: the mean return of the episodes that ended.
PROGRESS_METRIC = "episode_return"


def seed_keys(seeds):
    """One PRNG key per seed, stacked: ``[S, 2]``."""
    return jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])


def default_ids(config) -> dict:
    """A run's identifying columns: its env, penalty and kernel (the checkpoint's name)."""
    pen = config.hparams.penalty
    return {"env": config.env, "penalty": pen.penalty, "kernel": pen.kernel}


def make_chunk(config: TrainConfig):
    """``chunk(state, hparams, k) -> (state, metrics[k])``: ``k`` training steps in a scan."""
    train_step = make_train_step(config)

    def chunk(state, hparams, length):
        return jax.lax.scan(lambda s, _: train_step(s, hparams), state, None, length=length)

    return chunk


@functools.cache
def _programs(config: TrainConfig):
    # Jitted, seed-vmapped programs, shared by every run of the same config in a process
    # (a resumed run reuses what the first one compiled).
    init = jax.jit(jax.vmap(functools.partial(init_train_state, config)))
    chunk = make_chunk(config)

    @functools.cache
    def chunk_of(length):
        return jax.jit(jax.vmap(functools.partial(chunk, length=length), in_axes=(0, None)))

    return init, chunk_of, jax.jit(jax.vmap(make_evaluate(config)))


class BraxBackend:
    """:class:`~cimppo_jax.runs.backend.Backend` of the fused Brax trainer.

    ``len(seeds)`` seeds of ``config`` are vmapped into one program; each chunk of ``k``
    updates is one compiled call (cached per config and ``k``). ``ids`` defaults to
    :func:`default_ids`. Evaluation after update ``u`` uses keys folded from the seeds'
    keys and ``u``, so it is the same in a resumed run.
    """

    guarded_metrics = GUARDED_METRICS
    progress_metric = PROGRESS_METRIC

    def __init__(self, config: TrainConfig, seeds=(0,), ids=None):
        if not isinstance(config, TrainConfig):
            raise ValueError(f"config must be a TrainConfig, got {type(config).__name__}")
        self.config = config
        self.seeds = [int(s) for s in seeds]
        if not self.seeds:
            raise ValueError("need at least one seed")
        self.ids = dict(ids) if ids else default_ids(config)
        self.num_updates = config.num_updates
        self.steps_per_update = config.steps_per_update
        self.meta = {"env": config.env, "num_envs": config.num_envs,
                     "unroll_length": config.unroll_length,
                     "total_steps": config.total_steps}  # fmt: skip
        self._keys = seed_keys(self.seeds)
        self._init, self._chunk_of, self._evaluate = _programs(config)

    def init_state(self):
        return self._init(self._keys)

    def advance(self, state, k):
        return self._chunk_of(k)(state, self.config.hparams)

    def evaluate(self, state, update):
        fold = jax.vmap(jax.random.fold_in, in_axes=(0, None))
        return self._evaluate(state.learner.params, fold(self._keys, EVAL_KEY_SALT + update))

    def params_of(self, state):
        return state.learner.params

    def close(self):
        pass  # the compiled programs stay cached for the next run of this config


def run_brax(
    config: TrainConfig,
    seeds=(0,),
    *,
    out_dir,
    ids=None,
    resume: bool = False,
    options: RunOptions | None = None,
    loggers=None,
) -> RunResult:
    """Trains ``len(seeds)`` seeds of ``config`` in one program, logging to ``out_dir``.

    Rows go to ``loggers`` (default: ``out_dir/metrics.csv`` and ``metrics.jsonl``, see
    :mod:`cimppo_jax.runs.loggers`), checkpoints to
    ``out_dir/checkpoints/<env>_<penalty>_<kernel>`` (the values of ``ids``, which
    defaults to the config's env, penalty and kernel).
    """
    backend = BraxBackend(config, seeds, ids=ids)
    return run_loop(backend, out_dir=out_dir, resume=resume, options=options, loggers=loggers)
