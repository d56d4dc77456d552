"""PPO configuration: static fields (shapes, counts, switches) apart from traced ones.

:class:`PPOConfig` is static (hashable; part of the compiled program). :class:`Hyperparams`
is a pytree of numbers (rates, discount, the penalty's alpha/sigma/epsilon...), so
``jax.vmap`` can sweep over it inside one compiled program.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from flax import struct

from cimppo_jax.config import PenaltyConfig, check_choice, check_number
from cimppo_jax.networks import ACTIVATIONS


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Static settings of the PPO update (changing one recompiles).

    Attributes:
      num_epochs: passes over each rollout batch.
      num_minibatches: minibatches per epoch; must divide the batch size.
      actor_widths, critic_widths, activation, shared_torso, state_dependent_std,
        init_log_std: the network (see :class:`cimppo_jax.ActorCritic`).
      normalize_obs: running observation normalisation, stored with the parameters.
      normalize_advantages: standardise advantages per minibatch.
      clip_value_loss: PPO-style clipped value loss (range ``Hyperparams.value_clip``).
      max_grad_norm: global gradient-norm clip; ``None`` disables it.
      adam_eps: Adam's epsilon.
    """

    num_epochs: int = 4
    num_minibatches: int = 32
    actor_widths: Sequence[int] = (64, 64)
    critic_widths: Sequence[int] = (64, 64)
    activation: str = "tanh"
    shared_torso: bool = False
    state_dependent_std: bool = False
    init_log_std: float = 0.0
    normalize_obs: bool = True
    normalize_advantages: bool = True
    clip_value_loss: bool = False
    max_grad_norm: float | None = 0.5
    adam_eps: float = 1e-5

    def __post_init__(self):
        object.__setattr__(self, "actor_widths", tuple(int(w) for w in self.actor_widths))
        object.__setattr__(self, "critic_widths", tuple(int(w) for w in self.critic_widths))
        for name in ("num_epochs", "num_minibatches"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if any(w < 1 for w in self.actor_widths + self.critic_widths):
            raise ValueError(
                f"network widths must be positive, got {self.actor_widths}, {self.critic_widths}"
            )
        check_choice("activation", self.activation, tuple(ACTIVATIONS))
        if self.max_grad_norm is not None:
            check_number("max_grad_norm", self.max_grad_norm, positive=True)
        check_number("adam_eps", self.adam_eps, positive=True)

    def check_batch(self, batch_size: int) -> None:
        """Raises ``ValueError`` unless ``num_minibatches`` divides ``batch_size``."""
        if batch_size % self.num_minibatches:
            raise ValueError(
                f"num_minibatches={self.num_minibatches} does not divide the batch of "
                f"{batch_size} transitions (num_envs x unroll_length); choose a divisor"
            )


@struct.dataclass
class Hyperparams:
    """Traced hyper-parameters: a pytree, so a sweep can vmap over any of them.

    Attributes:
      actor_lr, critic_lr: Adam learning rates of the policy and value parameters
        (Table III: 1e-4 and 2e-4).
      gamma: discount (Table III: 0.9).
      gae_lambda: GAE's lambda (1 gives the paper's bootstrapped discounted returns).
      vf_coef: weight of the value loss.
      ent_coef: weight of the entropy bonus.
      reward_scale: rewards are multiplied by this before GAE.
      value_clip: range of the clipped value loss.
      penalty: the policy penalty (:class:`cimppo_jax.PenaltyConfig`).
    """

    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    reward_scale: float = 1.0
    value_clip: float = 0.2
    penalty: PenaltyConfig = dataclasses.field(default_factory=PenaltyConfig)

    def __post_init__(self):
        check_number("actor_lr", self.actor_lr, positive=True)
        check_number("critic_lr", self.critic_lr, positive=True)
        check_number("gamma", self.gamma, nonnegative=True)
        check_number("gae_lambda", self.gae_lambda, nonnegative=True)
        check_number("vf_coef", self.vf_coef, nonnegative=True)
        check_number("ent_coef", self.ent_coef, nonnegative=True)
        check_number("reward_scale", self.reward_scale, positive=True)
        check_number("value_clip", self.value_clip, positive=True)
        for name in ("gamma", "gae_lambda"):
            check_number(name, getattr(self, name), below=1.0 + 1e-12)
