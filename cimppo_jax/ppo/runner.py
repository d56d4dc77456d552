"""Runs the fused Brax trainer from Python: seeds vmapped, in compiled chunks.

The training step is :func:`cimppo_jax.ppo.brax_trainer.make_train_step`; the host loop
(progress, logging, evaluation, checkpoints, resume) is :func:`cimppo_jax.runs.loop.run_loop`.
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


def seed_keys(seeds):
    """One PRNG key per seed, stacked: ``[S, 2]``."""
    return jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])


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


def run_brax(
    config: TrainConfig,
    seeds=(0,),
    *,
    out_dir,
    ids=None,
    resume: bool = False,
    options: RunOptions | None = None,
) -> RunResult:
    """Trains ``len(seeds)`` seeds of ``config`` in one program, logging to ``out_dir``.

    Rows go to ``out_dir/metrics.csv`` (see :mod:`cimppo_jax.runs.metrics`), checkpoints
    to ``out_dir/checkpoints/<env>_<penalty>_<kernel>``. ``ids`` defaults to the config's
    env, penalty and kernel.
    """
    options = options or RunOptions()
    seeds = [int(s) for s in seeds]
    pen = config.hparams.penalty
    ids = ids or {"env": config.env, "penalty": pen.penalty, "kernel": pen.kernel}
    keys = seed_keys(seeds)
    init, chunk_of, evaluate = _programs(config)
    init_state = init(keys)

    def advance(state, k):
        return chunk_of(k)(state, config.hparams)

    def evaluate_state(state, update):
        eval_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(keys, EVAL_KEY_SALT + update)
        return evaluate(state.learner.params, eval_keys)

    meta = {"env": config.env, "num_envs": config.num_envs,
            "unroll_length": config.unroll_length, "total_steps": config.total_steps}  # fmt: skip
    return run_loop(
        init_state=init_state,
        advance=advance,
        evaluate=evaluate_state,
        params_of=lambda s: s.learner.params,
        num_updates=config.num_updates,
        steps_per_update=config.steps_per_update,
        seeds=seeds,
        ids=ids,
        out_dir=out_dir,
        resume=resume,
        options=options,
        meta=meta,
    )
