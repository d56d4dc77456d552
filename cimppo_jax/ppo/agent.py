"""The agent: network parameters with the observation normaliser, and acting.

Shared by the fused Brax trainer and the Gymnasium host adapter.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from cimppo_jax.ppo.config import PPOConfig
from cimppo_jax.ppo.networks import ActorCritic, policy_distribution
from cimppo_jax.ppo.normalizer import RunningStats, init_running_stats, normalize


@struct.dataclass
class AgentParams:
    """Everything a policy needs to act: network weights and observation statistics."""

    network: dict
    obs_stats: RunningStats


def make_network(config: PPOConfig, action_dim: int) -> ActorCritic:
    """The actor-critic of ``config.network`` for ``action_dim`` actions."""
    return config.network.make(action_dim)


def init_agent(network: ActorCritic, obs_size: int, key) -> AgentParams:
    """Fresh parameters and empty observation statistics."""
    net = network.init(key, jnp.zeros((1, obs_size)))
    return AgentParams(network=net, obs_stats=init_running_stats(obs_size))


def apply_agent(network: ActorCritic, params: AgentParams, obs, normalize_obs: bool):
    """``(mean, std, value)`` for raw observations ``obs [..., obs_size]``."""
    if normalize_obs:
        obs = normalize(params.obs_stats, obs)
    return network.apply(params.network, obs)


def sample_action(network, params: AgentParams, obs, key, normalize_obs: bool):
    """Samples an (unclipped) action and returns what the update needs about it.

    Returns ``(action, log_prob, mean, std, value)``: the rollout keeps the old policy's
    Gaussian, log-probability and value in the :class:`~cimppo_jax.ppo.update.Transition`
    so that the update does not compute them again.
    """
    mean, std, value = apply_agent(network, params, obs, normalize_obs)
    action = mean + std * jax.random.normal(key, mean.shape, mean.dtype)
    return action, policy_distribution(mean, std).log_prob(action), mean, std, value


def act(network, params: AgentParams, obs, key, normalize_obs: bool, deterministic=False):
    """Samples an (unclipped) action; ``deterministic`` returns the mean action.

    Returns ``(action, log_prob)``. Actions are clipped to the env's bounds only when
    stepping, so the log-probability is that of the sampled Gaussian action.
    """
    mean, std, _ = apply_agent(network, params, obs, normalize_obs)
    if deterministic:
        return mean, policy_distribution(mean, std).log_prob(mean)
    action = mean + std * jax.random.normal(key, mean.shape, mean.dtype)
    return action, policy_distribution(mean, std).log_prob(action)
