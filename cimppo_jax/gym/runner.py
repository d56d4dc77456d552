"""Runs the Gymnasium host adapter with the Brax runner's logging, checkpoints and resume.

The host loop (progress, ``metrics.csv``/``metrics.jsonl`` rows, periodic evaluation,
atomic checkpoints after every chunk, exact resume, Ctrl-C, the stop on a non-finite loss
or parameter) is :func:`cimppo_jax.runs.loop.run_loop`, the one :func:`run_brax` uses;
this module supplies its ``advance`` (``k`` host rollouts and shared updates) and
``evaluate`` (deterministic mean-action episodes).

Checkpoints hold the device state (:class:`~cimppo_jax.gym.trainer.GymTrainState`:
parameters, optimiser, KL beta, RNG keys, observation and reward statistics, episode
counts). The Gymnasium envs are not in it (a Box2D world cannot be saved): a resumed run
continues every seed's learner exactly from the checkpointed update and restarts its envs
with fresh episodes, seeded from the seed and that update. ``metrics.csv`` has one row per
seed per update either way, none missing and none twice.
"""

from __future__ import annotations

import numpy as np

from cimppo_jax.gym.trainer import GymTrainConfig, GymTrainer
from cimppo_jax.runs.loop import RunOptions, RunResult, run_loop


def make_advance(trainer: GymTrainer):
    """``advance(state, k) -> (state, metrics [S, k])``: ``k`` rollouts and updates."""

    def advance(state, k):
        history = []
        for _ in range(k):
            state, metrics = trainer.train_step(state)
            history.append(metrics)
        return state, {key: np.stack([m[key] for m in history], axis=1) for key in history[0]}

    return advance


def make_evaluate(trainer: GymTrainer, num_episodes: int | None = None):
    """``evaluate(state, update) -> {"eval_return", "eval_length"}``, each ``[S]``."""

    def evaluate(state, update):
        returns, lengths = trainer.evaluate(state.learner.params, num_episodes, round_=update)
        return {"eval_return": returns.mean(axis=1), "eval_length": lengths.mean(axis=1)}

    return evaluate


def run_gym(
    config: GymTrainConfig,
    seeds=(0,),
    *,
    out_dir,
    ids=None,
    resume: bool = False,
    options: RunOptions | None = None,
    video_path=None,
) -> RunResult:
    """Trains ``len(seeds)`` seeds of ``config`` in this process, logging to ``out_dir``.

    Same interface and files as :func:`cimppo_jax.ppo.runner.run_brax`: rows go to
    ``out_dir/metrics.csv``, checkpoints to ``out_dir/checkpoints/<env>_<penalty>_<kernel>``.
    ``video_path`` (optional): after a complete run, a GIF (or, with imageio, an ``.mp4``)
    of one deterministic episode of the first seed.
    """
    options = options or RunOptions()
    seeds = [int(s) for s in seeds]
    pen = config.hparams.penalty
    ids = ids or {"env": config.env, "penalty": pen.penalty, "kernel": pen.kernel}
    trainer = GymTrainer(config, seeds)
    meta = {"env": config.env, "backend": "gymnasium", "num_envs": config.num_envs,
            "unroll_length": config.unroll_length, "total_steps": config.total_steps}  # fmt: skip
    try:
        result = run_loop(
            init_state=trainer.init_state(),
            advance=make_advance(trainer),
            evaluate=make_evaluate(trainer),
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
        if video_path is not None and result.complete:
            trainer.record_episode(result.state.learner.params, video_path)
        return result
    finally:
        try:
            trainer.close()
        except Exception:  # async workers may already be gone after a Ctrl-C
            pass
