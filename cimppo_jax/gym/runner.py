"""Runs the Gymnasium host adapter with the Brax runner's logging, checkpoints and resume.

:class:`GymBackend` hands :class:`~cimppo_jax.gym.trainer.GymTrainer` to the host loop
(progress, rows, periodic evaluation, atomic checkpoints after every chunk, exact resume,
Ctrl-C, the stop on a non-finite loss or parameter) of
:func:`cimppo_jax.runs.loop.run_loop`, the one :func:`~cimppo_jax.brax.runner.run_brax` uses:
its ``advance`` is ``k`` host rollouts and shared updates, its ``evaluate`` deterministic
mean-action episodes.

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
from cimppo_jax.penalties.cim import frozen_hint
from cimppo_jax.policy import PolicySpec
from cimppo_jax.ppo.rows import GUARDED_METRICS, PROGRESS_METRIC, default_ids
from cimppo_jax.runs.backend import BackendDefaults
from cimppo_jax.runs.configio import config_to_dict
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


class GymBackend(BackendDefaults):
    """:class:`~cimppo_jax.runs.backend.Backend` of the Gymnasium host adapter.

    ``ids`` defaults to the config's env, penalty and kernel. ``video_path`` (optional):
    the final evaluation (after the last update) also saves a GIF (or, with imageio, an
    ``.mp4``) of one deterministic episode of the first seed (of the first grid point).

    ``grid`` (optional, ``{name: values}`` over traced hyper-parameters): every grid point
    x seed is one more row, as in :class:`~cimppo_jax.brax.runner.BraxBackend` (rows
    point-major, a row's envs and keys are its seed's, a column per swept field); the
    points are in ``meta["grid"]``, so a resume under another grid is refused.
    """

    guarded_metrics = GUARDED_METRICS
    progress_metric = PROGRESS_METRIC

    def __init__(self, config: GymTrainConfig, seeds=(0,), ids=None, video_path=None, grid=None):
        self.config = config
        self.trainer = GymTrainer(config, seeds, grid=grid)  # checks config, seeds, grid
        self.seeds = list(self.trainer.seeds)
        self.grid_columns = self.trainer.grid_columns
        self.ids = dict(ids) if ids else default_ids(config)
        self.num_updates = config.num_updates
        self.steps_per_update = config.steps_per_update
        # The resolved settings, stored with every checkpoint and checked on resume.
        self.meta = {"backend": "gymnasium", "config": config_to_dict(config)}
        self.frozen_hint = frozen_hint(config.hparams.penalty)
        if grid:  # only then, so checkpoints written before grids existed still resume
            self.meta["grid"] = self.trainer.points
        self.video_path = video_path
        self.advance = make_advance(self.trainer)
        self._evaluate = make_evaluate(self.trainer)

    def init_state(self):
        return self.trainer.init_state()

    def evaluate(self, state, update):
        result = self._evaluate(state, update)
        if self.video_path is not None and update >= self.num_updates:
            self.trainer.record_episode(state.learner.params, self.video_path)
        return result

    def params_of(self, state):
        return state.learner.params

    def policy_spec(self) -> PolicySpec:
        """What a policy file of this run needs besides the weights (:mod:`cimppo_jax.policy`)."""
        spec, ppo = self.trainer.spec, self.config.ppo
        return PolicySpec(
            ppo.network, ppo.normalize_obs, spec.obs_size, spec.action_low, spec.action_high
        )

    def close(self):
        try:
            self.trainer.close()
        except Exception:  # async workers may already be gone after a Ctrl-C
            pass


def run_gym(
    config: GymTrainConfig,
    seeds=(0,),
    *,
    out_dir,
    ids=None,
    resume: bool = False,
    options: RunOptions | None = None,
    video_path=None,
    loggers=None,
    grid=None,
) -> RunResult:
    """Trains ``len(seeds)`` seeds of ``config`` in this process, logging to ``out_dir``.

    Same interface and files as :func:`cimppo_jax.brax.runner.run_brax`: rows go to
    ``loggers`` (default ``out_dir/metrics.csv`` and ``metrics.jsonl``), checkpoints to
    ``out_dir/checkpoints/<env>_<penalty>_<kernel>``. ``video_path`` and ``grid``
    (``{name: values}``, every point x seed a row of one program): see :class:`GymBackend`.
    """
    backend = GymBackend(config, seeds, ids=ids, video_path=video_path, grid=grid)
    return run_loop(backend, out_dir=out_dir, resume=resume, options=options, loggers=loggers)
