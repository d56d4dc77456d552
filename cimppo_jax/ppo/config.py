"""PPO configuration: static fields (shapes, counts, switches) apart from traced ones.

:class:`PPOConfig` is static (hashable; part of the compiled program). :class:`Hyperparams`
is a pytree of numbers (rates, discount, the penalty's alpha/sigma/epsilon...), so
``jax.vmap`` can sweep over it inside one compiled program. :class:`RolloutConfig` is the
rollout shape and budget that both trainers share (the fused Brax trainer's
:class:`~cimppo_jax.brax.trainer.TrainConfig` and the Gymnasium adapter's
:class:`~cimppo_jax.gym.trainer.GymTrainConfig` extend it), validated in one place.
"""

from __future__ import annotations

import dataclasses

from flax import struct

from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.validation import check_bool, check_choice, check_number, check_positive_int

#: How ``max_grad_norm`` is applied: to the actor's and the critic's gradients each on its
#: own (so a large policy-penalty gradient cannot shrink the critic's step), or to all
#: parameters together (the usual PPO implementation).
GRAD_CLIPS = ("per_group", "global")


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Static settings of the PPO update (changing one recompiles).

    Attributes:
      num_epochs: passes over each rollout batch.
      num_minibatches: minibatches per epoch; must divide the batch size.
      network: the actor-critic (:class:`cimppo_jax.ppo.networks.NetworkConfig`).
      normalize_obs: running observation normalisation, stored with the parameters.
      normalize_advantages: standardise advantages per minibatch.
      normalize_reward: divide rewards by a running std of the discounted return (per env,
        as Gymnasium's ``NormalizeReward``) before GAE.
      anneal_lr: decay both learning rates linearly towards 0 over the run (update ``u`` of
        ``U`` uses ``lr * max(1 - u / U, 1 / U)``); the rates stay traced.
      clip_value_loss: PPO-style clipped value loss (range ``Hyperparams.value_clip``).
      max_grad_norm: gradient-norm clip; ``None`` disables it.
      grad_clip: ``"per_group"`` (actor and critic clipped each on its own) or ``"global"``.
      adam_eps: Adam's epsilon.
    """

    num_epochs: int = 4
    num_minibatches: int = 32
    network: NetworkConfig = NetworkConfig()
    normalize_obs: bool = True
    normalize_advantages: bool = True
    normalize_reward: bool = False
    anneal_lr: bool = False
    clip_value_loss: bool = False
    max_grad_norm: float | None = 0.5
    grad_clip: str = "per_group"
    adam_eps: float = 1e-5

    def __post_init__(self):
        check_positive_int("num_epochs", self.num_epochs)
        check_positive_int("num_minibatches", self.num_minibatches)
        if not isinstance(self.network, NetworkConfig):
            raise ValueError(f"network must be a NetworkConfig, got {self.network!r}")
        for name in (
            "normalize_obs",
            "normalize_advantages",
            "normalize_reward",
            "anneal_lr",
            "clip_value_loss",
        ):
            check_bool(name, getattr(self, name))
        if self.max_grad_norm is not None:
            check_number("max_grad_norm", self.max_grad_norm, positive=True)
        check_choice("grad_clip", self.grad_clip, GRAD_CLIPS)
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
      actor_lr: Adam learning rate of the policy parameters (Table III: 1e-4).
      critic_lr: Adam learning rate of the value parameters (Table III: 2e-4).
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


@struct.dataclass
class RolloutConfig:
    """What both trainers share: the rollout's shape, the budget, evaluation, PPO settings.

    Static fields shape the compiled program or the host loop; ``hparams`` is traced.
    Validated at construction, before anything compiles.

    Attributes:
      num_envs: parallel environments (per seed).
      unroll_length: policy steps per env per update; batch = num_envs x unroll_length.
      total_steps: env steps per seed; rounded down to whole updates (at least one: a
        smaller budget is an error).
      num_eval_episodes: episodes per deterministic evaluation, per seed.
      max_episode_steps: time limit (a truncation, bootstrapped in GAE); ``None`` keeps the
        env's own (1000 steps for Brax envs, which have none).
      ppo: static PPO settings.
      hparams: traced hyper-parameters, the penalty among them.
    """

    num_envs: int = struct.field(pytree_node=False, default=2048)
    unroll_length: int = struct.field(pytree_node=False, default=16)
    total_steps: int = struct.field(pytree_node=False, default=2_000_000)
    num_eval_episodes: int = struct.field(pytree_node=False, default=128)
    max_episode_steps: int | None = struct.field(pytree_node=False, default=None)
    ppo: PPOConfig = struct.field(pytree_node=False, default_factory=PPOConfig)
    hparams: Hyperparams = dataclasses.field(default_factory=Hyperparams)

    def __post_init__(self):
        for name in ("num_envs", "unroll_length", "total_steps", "num_eval_episodes"):
            check_positive_int(name, getattr(self, name))
        check_positive_int("max_episode_steps", self.max_episode_steps, allow_none=True)
        if not isinstance(self.ppo, PPOConfig):
            raise ValueError(f"ppo must be a PPOConfig, got {type(self.ppo).__name__}")
        if not isinstance(self.hparams, Hyperparams):
            raise ValueError(f"hparams must be a Hyperparams, got {type(self.hparams).__name__}")
        self.ppo.check_batch(self.num_envs * self.unroll_length)
        if self.total_steps < self.steps_per_update:
            raise ValueError(
                f"total_steps={self.total_steps} is less than one update "
                f"({self._steps_per_update_text} = {self.steps_per_update})"
            )

    _steps_per_update_text = "num_envs x unroll_length"

    @property
    def steps_per_update(self) -> int:
        """Env steps per seed per update."""
        return self.num_envs * self.unroll_length

    @property
    def num_updates(self) -> int:
        """Whole updates in ``total_steps``."""
        return self.total_steps // self.steps_per_update
