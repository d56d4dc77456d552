"""Actor-critic networks (Flax) with a diagonal Gaussian policy (distrax).

Parameter names carry the role: modules whose name starts with ``critic`` belong to the
value function, everything else (``actor_*``, ``log_std``, a shared ``torso``) to the
policy. The trainer uses these names to give actor and critic their own learning rates.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from cimppo_jax.validation import check_bool, check_choice, check_number

ACTIVATIONS = {
    "tanh": nn.tanh,
    "relu": nn.relu,
    "elu": nn.elu,
    "swish": nn.swish,
    "silu": nn.silu,
    "gelu": nn.gelu,
}


def _dense(features, scale, name=None):
    return nn.Dense(
        features,
        kernel_init=nn.initializers.orthogonal(scale),
        bias_init=nn.initializers.zeros,
        name=name,
    )


class MLP(nn.Module):
    """Stack of Dense layers with orthogonal init, activation after every layer."""

    widths: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, x):
        act = ACTIVATIONS[self.activation]
        for w in self.widths:
            x = act(_dense(w, np.sqrt(2.0))(x))
        return x


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """The actor-critic's architecture: the one place these settings are spelled out.

    Attributes:
      actor_widths, critic_widths: hidden widths of the two torsos.
      activation: a name from :data:`ACTIVATIONS`.
      shared_torso: one torso (``actor_widths``) feeding both heads.
      state_dependent_std: predict log-std from the state instead of a free vector.
      init_log_std: initial log standard deviation.
      min_std: floor added to the standard deviation (keeps ratios finite).
    """

    actor_widths: Sequence[int] = (64, 64)
    critic_widths: Sequence[int] = (64, 64)
    activation: str = "tanh"
    shared_torso: bool = False
    state_dependent_std: bool = False
    init_log_std: float = 0.0
    min_std: float = 1e-6

    def __post_init__(self):
        for name in ("actor_widths", "critic_widths"):
            widths = getattr(self, name)
            if isinstance(widths, (int, str)) or not all(
                isinstance(w, (int, np.integer)) and not isinstance(w, bool) for w in widths
            ):
                raise ValueError(f"{name} must be a sequence of ints, got {widths!r}")
            if any(w < 1 for w in widths):
                raise ValueError(f"{name} must be positive, got {tuple(widths)}")
            object.__setattr__(self, name, tuple(int(w) for w in widths))
        check_choice("activation", self.activation, tuple(ACTIVATIONS))
        check_bool("shared_torso", self.shared_torso)
        check_bool("state_dependent_std", self.state_dependent_std)
        check_number("init_log_std", self.init_log_std)
        check_number("min_std", self.min_std, nonnegative=True)

    def make(self, action_dim: int) -> ActorCritic:
        """The :class:`ActorCritic` of this architecture for ``action_dim`` actions."""
        return ActorCritic(action_dim=action_dim, config=self)


class ActorCritic(nn.Module):
    """Diagonal Gaussian policy and state-value function.

    Attributes:
      action_dim: size of the action vector.
      config: the architecture (:class:`NetworkConfig`).
    """

    action_dim: int
    config: NetworkConfig = NetworkConfig()

    @nn.compact
    def __call__(self, obs):
        """Returns ``(mean [..., d], std [..., d], value [...])``."""
        c = self.config
        if c.shared_torso:
            h = MLP(c.actor_widths, c.activation, name="torso")(obs)
            h_actor = h_critic = h
        else:
            h_actor = MLP(c.actor_widths, c.activation, name="actor_torso")(obs)
            h_critic = MLP(c.critic_widths, c.activation, name="critic_torso")(obs)
        mean = _dense(self.action_dim, 0.01, "actor_mean")(h_actor)
        if c.state_dependent_std:
            log_std = nn.Dense(
                self.action_dim,
                kernel_init=nn.initializers.orthogonal(0.01),
                bias_init=nn.initializers.constant(c.init_log_std),
                name="actor_log_std",
            )(h_actor)
        else:
            log_std = self.param(
                "log_std", nn.initializers.constant(c.init_log_std), (self.action_dim,)
            )
            log_std = jnp.broadcast_to(log_std, mean.shape)
        std = jnp.exp(log_std) + c.min_std
        value = _dense(1, 1.0, "critic_head")(h_critic)
        return mean, std, value[..., 0]


def policy_distribution(mean, std) -> distrax.Distribution:
    """The diagonal Gaussian policy ``N(mean, diag(std^2))`` as a distrax distribution."""
    return distrax.MultivariateNormalDiag(mean, std)


def is_critic_param(path) -> bool:
    """True for parameters of the value function (by module name, see module docstring)."""
    names = [getattr(p, "key", getattr(p, "name", str(p))) for p in path]
    return any(str(n).startswith("critic") for n in names)


def param_labels(params):
    """``"actor"`` / ``"critic"`` label for every leaf of ``params`` (for per-part rates)."""
    return jax.tree_util.tree_map_with_path(
        lambda path, _: "critic" if is_critic_param(path) else "actor", params
    )
