"""The one place the benchmark builds cimppo_jax configs (and reads their field names).

Everything that constructs a :class:`PPOConfig`, :class:`TrainConfig`, :class:`Hyperparams`
or a Gymnasium preset config, or reads a config field that names the network or the time
limit, is here, so a change to the config API is adapted in this module alone.
"""

from __future__ import annotations

import dataclasses

from cimppo_jax.brax.trainer import TrainConfig, env_args, make_env
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig
from experiments.bench.settings import NETS, PUBLISHED, Setting

HOST_PRESET = "tuned"
HOST_PENALTY = "cim"  # the presets' default; the penalty barely matters to the host loop


def hyperparams(penalty: str) -> Hyperparams:
    """Brax's published hyper-parameters (:data:`PUBLISHED`) with ``penalty``."""
    p = PUBLISHED
    return Hyperparams(
        actor_lr=p["learning_rate"],
        critic_lr=p["learning_rate"],
        gamma=p["discounting"],
        gae_lambda=p["gae_lambda"],
        vf_coef=p["vf_loss_coefficient"],
        ent_coef=p["entropy_cost"],
        reward_scale=p["reward_scaling"],
        penalty=PenaltyConfig(penalty=penalty, epsilon=p["clipping_epsilon"]),
    )


def ppo_config(s: Setting) -> PPOConfig:
    net = NETS[s.net]
    return PPOConfig(
        num_epochs=s.num_epochs,
        num_minibatches=s.num_minibatches,
        network=NetworkConfig(
            actor_widths=net.actor, critic_widths=net.critic, activation=net.activation
        ),
        normalize_obs=True,
        max_grad_norm=PUBLISHED["max_grad_norm"],
    )


def train_config(s: Setting, penalty: str = "clip", total_steps: int | None = None):
    """Our fused trainer's config of ``s``: one call's steps unless ``total_steps`` is given."""
    return TrainConfig(
        env=s.env,
        backend=s.backend,
        max_episode_steps=s.episode_length,
        num_envs=s.num_envs,
        unroll_length=s.unroll_length,
        total_steps=total_steps or s.steps_per_call,
        ppo=ppo_config(s),
        hparams=hyperparams(penalty),
    )


def brax_env(config: TrainConfig):
    """The wrapped Brax env our trainer steps for ``config``."""
    return make_env(*env_args(config))


def host_config(name: str, unroll_length: int | None = None):
    """The ``tuned`` Gymnasium preset of ``name``, optionally with a shorter unroll.

    A shorter unroll keeps the preset's minibatch size and epochs (the number of
    minibatches shrinks with the batch), so the update work per env step is unchanged.
    """
    from cimppo_jax.gym.presets import make_config

    config = make_config(HOST_PRESET, name, penalty=HOST_PENALTY)
    if unroll_length is None or unroll_length >= config.unroll_length:
        return config
    minibatch = config.num_envs * config.unroll_length // config.ppo.num_minibatches
    num_minibatches = max(1, config.num_envs * unroll_length // minibatch)
    return dataclasses.replace(
        config,
        unroll_length=unroll_length,
        total_steps=config.num_envs * unroll_length,
        ppo=dataclasses.replace(config.ppo, num_minibatches=num_minibatches),
    )
