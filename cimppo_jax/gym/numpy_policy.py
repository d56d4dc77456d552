"""The actor's forward pass in NumPy, for host loops that step a few cheap envs.

A host loop (:mod:`cimppo_jax.gym.trainer`) needs the policy once per env step. A jitted
JAX call costs a fixed dispatch (tens of microseconds on a CPU) whatever the batch; for a
handful of Pendulum envs that is more than the env step itself. The parameters do not
change within a rollout, so the host copies them once (:func:`host_actor`) and evaluates
the small MLP in NumPy: the same function as :func:`cimppo_jax.ppo.agent.apply_agent`'s
``(mean, std)``, to float32 rounding.

Parameters may carry leading batch axes (a seed axis ``S``): then observations are
``[*B, N, obs_size]`` and every seed uses its own weights (``np.matmul`` broadcasts).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np

from cimppo_jax.ppo.networks import ACTIVATIONS, NetworkConfig

_SQRT_2_OVER_PI = math.sqrt(2.0 / math.pi)


def _sigmoid(x):
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # no overflow for large |x|


def _elu(x):
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def _gelu(x):  # flax's nn.gelu default: the tanh approximation
    return 0.5 * x * (1.0 + np.tanh(_SQRT_2_OVER_PI * (x + 0.044715 * x**3)))


#: NumPy versions of :data:`cimppo_jax.ppo.networks.ACTIVATIONS`, by the same names.
NUMPY_ACTIVATIONS = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0),
    "elu": _elu,
    "swish": lambda x: x * _sigmoid(x),
    "silu": lambda x: x * _sigmoid(x),
    "gelu": _gelu,
}
assert set(NUMPY_ACTIVATIONS) == set(ACTIVATIONS), "every network activation needs a NumPy one"


@dataclasses.dataclass(frozen=True)
class HostActor:
    """The actor's parameters as host NumPy arrays, laid out for :func:`actor_forward`.

    Attributes:
      torso: ``((kernel, bias), ...)`` of the actor torso (or the shared one), in order.
      mean_head: ``(kernel, bias)`` of the mean.
      log_std_head: ``(kernel, bias)`` of a state-dependent log-std, else ``None``.
      std: ``exp(log_std) + min_std`` of a free log-std ``[*B, d]`` (the same for every
        observation, so computed once), else ``None``.
      obs_mean, obs_std: the normaliser's shift and scale ``[*B, obs_size]`` (``None``:
        no observation normalisation).
      activation, min_std, clip: the network's activation name, its std floor and the
        normaliser's clip.
    """

    torso: tuple
    mean_head: tuple
    log_std_head: tuple | None
    std: np.ndarray | None
    obs_mean: np.ndarray | None
    obs_std: np.ndarray | None
    activation: str
    min_std: float
    clip: float


def _dense(module) -> tuple:
    return np.asarray(module["kernel"]), np.asarray(module["bias"])


def host_actor(
    params, config: NetworkConfig, normalize_obs: bool, clip: float = 10.0, eps: float = 1e-8
) -> HostActor:
    """Copies an :class:`~cimppo_jax.ppo.agent.AgentParams`' actor to the host (once).

    ``clip`` and ``eps`` are :func:`cimppo_jax.ppo.normalizer.normalize`'s defaults, the ones
    :func:`~cimppo_jax.ppo.agent.apply_agent` uses.
    """
    params = jax.device_get(params)
    net = params.network["params"]
    torso_name = "torso" if config.shared_torso else "actor_torso"
    torso = net[torso_name]
    layers = sorted(torso, key=lambda name: int(name.rsplit("_", 1)[1]))  # Dense_0, Dense_1...
    obs_mean = obs_std = None
    if normalize_obs:
        stats = params.obs_stats
        count = np.asarray(stats.count, np.float32)[..., None]
        var = np.asarray(stats.m2, np.float32) / np.maximum(count, 1.0)
        obs_std = np.where(count > 0, np.sqrt(var + np.float32(eps)), 1.0).astype(np.float32)
        obs_mean = np.asarray(stats.mean, np.float32)
    return HostActor(
        torso=tuple(_dense(torso[name]) for name in layers),
        mean_head=_dense(net["actor_mean"]),
        log_std_head=_dense(net["actor_log_std"]) if config.state_dependent_std else None,
        std=None
        if config.state_dependent_std
        else _std(np.asarray(net["log_std"]), config.min_std),
        obs_mean=obs_mean,
        obs_std=obs_std,
        activation=config.activation,
        min_std=float(config.min_std),
        clip=float(clip),
    )


def _std(log_std, min_std):
    return (np.exp(log_std) + np.float32(min_std)).astype(np.float32)


def _apply_dense(x, layer):
    kernel, bias = layer
    return np.matmul(x, kernel) + bias[..., None, :]


def actor_forward(actor: HostActor, obs: np.ndarray):
    """``(mean, std)``, each ``[*B, N, d]``, of raw observations ``obs [*B, N, obs_size]``.

    ``clip((obs - mean) / std, -clip, clip)`` when normalising (as
    :func:`cimppo_jax.ppo.normalizer.normalize`), the torso, the mean head and
    ``std = exp(log_std) + min_std``: :class:`cimppo_jax.ppo.networks.ActorCritic`'s policy.
    A free log-std gives a read-only broadcast ``std``.
    """
    x = np.asarray(obs, np.float32)
    if actor.obs_mean is not None:
        x = np.clip(
            (x - actor.obs_mean[..., None, :]) / actor.obs_std[..., None, :],
            -actor.clip,
            actor.clip,
        )
    act = NUMPY_ACTIVATIONS[actor.activation]
    for layer in actor.torso:
        x = act(_apply_dense(x, layer))
    mean = _apply_dense(x, actor.mean_head)
    if actor.log_std_head is not None:
        return mean, _std(_apply_dense(x, actor.log_std_head), actor.min_std)
    return mean, np.broadcast_to(actor.std[..., None, :], mean.shape)


def gaussian_log_prob(action, mean, std):
    """``log N(action; mean, diag(std^2))`` summed over the last axis (distrax's value)."""
    z = (action - mean) / std
    d = action.shape[-1]
    return (
        -0.5 * np.sum(z * z, axis=-1)
        - np.sum(np.log(std), axis=-1)
        - 0.5 * d * math.log(2 * math.pi)
    ).astype(np.float32)
