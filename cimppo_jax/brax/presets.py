"""Settings for the fused trainer on Brax tasks, the same for all three penalties of a task.

Chosen to learn quickly on a CPU (see docs/RESULTS.md for what they reach); adapted from
Brax's published PPO settings (discount 0.97, Adam 3e-4, 4 epochs, normalised
observations) with fewer environments and longer unrolls.
"""

from __future__ import annotations

from cimppo_jax.brax.trainer import TrainConfig
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig

#: The physics pipeline of a preset that names none.
DEFAULT_BACKEND = "generalized"
#: KL-PPO's target on the Brax tasks: Schulman et al.'s 0.01, not Table III's 0.1, at which
#: KL-PPO did not learn inverted_pendulum (a mean final return of 369 at 1M steps over 3
#: seeds, against 1000 at every other point of its grid, 0.003 to 0.3:
#: docs/results/fair-inverted_pendulum).
KL_TARGET = 0.01

_DEFAULT = dict(
    num_envs=2048,
    unroll_length=16,
    total_steps=20_000_000,
    ppo=PPOConfig(num_minibatches=32, num_epochs=4),
    hparams=dict(gamma=0.97, gae_lambda=0.95, actor_lr=3e-4, critic_lr=3e-4, ent_coef=1e-3),
)

PRESETS = {
    "inverted_pendulum": dict(
        backend="mjx",  # faster here, learns alike (docs/BENCHMARKS.md, "MJX")
        num_envs=512,
        unroll_length=16,
        total_steps=2_000_000,
        ppo=PPOConfig(num_minibatches=8, num_epochs=4),
        hparams=dict(gamma=0.97, gae_lambda=0.95, actor_lr=3e-4, critic_lr=3e-4),
    ),
    "inverted_double_pendulum": dict(
        num_envs=1024,
        unroll_length=16,
        total_steps=20_000_000,
        ppo=PPOConfig(num_minibatches=16, num_epochs=4),
        hparams=dict(gamma=0.97, gae_lambda=0.95, actor_lr=3e-4, critic_lr=3e-4),
    ),
    # generalized (the default) for the rest: their learning on mjx is not checked yet.
    "ant": dict(
        num_envs=2048,
        unroll_length=16,
        total_steps=50_000_000,
        ppo=PPOConfig(
            num_minibatches=32,
            num_epochs=4,
            network=NetworkConfig(
                actor_widths=(128, 128), critic_widths=(256, 256), activation="swish"
            ),
        ),
        hparams=dict(
            gamma=0.97,
            gae_lambda=0.95,
            actor_lr=3e-4,
            critic_lr=3e-4,
            reward_scale=0.1,
            ent_coef=1e-3,
        ),
    ),
}


def brax_config(
    env: str,
    penalty: PenaltyConfig,
    *,
    total_steps: int | None = None,
    backend: str | None = None,
    num_eval_episodes: int = 128,
) -> TrainConfig:
    """The preset :class:`TrainConfig` of ``env`` with ``penalty``.

    ``backend`` replaces the preset's physics pipeline (``None``: the preset's, else
    :data:`DEFAULT_BACKEND`; docs/BENCHMARKS.md has the measurements each choice rests on).

    ``total_steps`` replaces the preset's budget (at least one update, as the Gymnasium
    presets do). The sweep's other flags are applied to the result by
    :func:`experiments.sweep.cell_config`, the same way for both backends.
    """
    preset = dict(PRESETS.get(env, _DEFAULT))
    hp = Hyperparams(penalty=penalty, **preset.pop("hparams"))
    preset_backend = preset.pop("backend", DEFAULT_BACKEND)
    backend = preset_backend if backend is None else backend
    if total_steps is not None:
        preset["total_steps"] = max(int(total_steps), preset["num_envs"] * preset["unroll_length"])
    return TrainConfig(
        env=env, backend=backend, num_eval_episodes=num_eval_episodes, hparams=hp, **preset
    )
