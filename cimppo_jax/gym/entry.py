"""The Gymnasium host adapter's entry in the trainer table (:mod:`cimppo_jax.trainers`)."""

from __future__ import annotations

import dataclasses
import os

from cimppo_jax.gym.presets import make_config
from cimppo_jax.gym.trainer import GymTrainConfig

#: The config class of this trainer's runs.
CONFIG = GymTrainConfig


def preset(env, penalty, request):
    """The task's Gymnasium preset (``request.preset``: ``tuned``, ``paper``, ...) of
    ``penalty``'s name and kernel, with ``penalty`` itself as its penalty."""
    config = make_config(
        request.preset,
        env,
        penalty.penalty,
        penalty.kernel,
        total_steps=request.total_steps,
        vector=request.gym_vector,
        num_eval_episodes=request.eval_episodes,
    )
    hparams = dataclasses.replace(config.hparams, penalty=penalty)
    return dataclasses.replace(config, hparams=hparams)


def finish(config):
    return config


def preflight(config, rows, devices=None, placement="envs") -> None:
    """The task has a bounded Box action space."""
    from cimppo_jax.gym.envs import env_spec

    env_spec(config.env, config.max_episode_steps)


def run(config, seeds, *, devices=None, placement="envs", video=None, **common):
    """:func:`~cimppo_jax.gym.runner.run_gym`; with ``video``, the first row's episode is
    recorded on the host to ``<stem>.gif``."""
    from cimppo_jax.gym.runner import run_gym

    path = None
    if video is not None:
        path = f"{video.stem}.gif"
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    return run_gym(config, seeds, video_path=path, **common)
