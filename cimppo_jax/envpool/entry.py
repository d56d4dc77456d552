"""The envpool trainer's entry in the trainer table (:mod:`cimppo_jax.trainers`): the
Gymnasium trainer's presets (its row's ``preset_from``), fused on envpool's C++ ports."""

from __future__ import annotations

from cimppo_jax.envpool.trainer import EnvpoolTrainConfig

#: The config class of this trainer's runs.
CONFIG = EnvpoolTrainConfig


def finish(config):
    """The Gymnasium config, every flag applied, converted (one line if envpool is missing)."""
    from cimppo_jax.envpool import EnvpoolNotInstalledError, envpool_config

    try:
        return envpool_config(config)
    except EnvpoolNotInstalledError as e:
        raise ValueError(str(e)) from None


def preflight(config, rows, devices=None, placement="envs") -> None:
    return None  # finish() has checked the task and the install


def run(config, seeds, *, devices=None, placement="envs", video=None, **common):
    """:func:`~cimppo_jax.envpool.run_envpool` (no video: the trainer table says so)."""
    from cimppo_jax.envpool import run_envpool

    return run_envpool(config, seeds, **common)
