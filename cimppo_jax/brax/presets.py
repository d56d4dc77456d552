"""Settings for the fused trainer on Brax tasks, the same for all three penalties of a task.

Chosen to learn quickly on a CPU (see docs/RESULTS.md for what they reach); adapted from
Brax's published PPO settings (discount 0.97, Adam 3e-4, 4 epochs, normalised
observations) with fewer environments and longer unrolls. MuJoCo Playground's DM Control
tasks take Playground's published PPO settings (:func:`playground_preset`).
"""

from __future__ import annotations

from cimppo_jax.brax.trainer import TrainConfig, is_playground_env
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


#: The CPU adaptations of Playground's published PPO settings, each with its reason
#: (docs/USAGE.md, "MuJoCo Playground envs", has the commands of the measurements).
PLAYGROUND_CPU = dict(
    # 2048 envs published. An update trains on num_envs x unroll transitions, so its cost
    # per env step does not depend on the env count; 256 make updates of 7,680 transitions,
    # a few seconds each here, so a run logs, evaluates and checkpoints often.
    num_envs=256,
    # 16 epochs (num_updates_per_batch) published: 5 x 256 value layers over each
    # transition 16 times made the update the limit, 891 env steps/s on CartpoleSwingup
    # here (2 shared cores); 4 (Brax PPO's default, and this module's other presets') ran
    # 3,469 and learned (eval return 342 after 307k steps, seed 0).
    num_epochs=4,
)
#: Brax PPO's default networks, which Playground's DM Control settings keep: a 4 x 32
#: policy and a 5 x 256 value network, swish.
BRAX_PPO_NETWORK = NetworkConfig(
    actor_widths=(32,) * 4, critic_widths=(256,) * 5, activation="swish"
)


def playground_preset(env: str) -> dict:
    """The preset of a MuJoCo Playground env, as a :data:`PRESETS` row.

    Every env: MJX (``backend="mjx"``) and Playground's episode length and action repeat
    (:func:`cimppo_jax.brax.playground.env_settings`). A DM Control task also takes
    Playground's published Brax-PPO settings (``brax_ppo_config``): unroll, minibatches,
    budget, discount, learning rate (both networks), entropy cost, reward scaling,
    observation normalisation, Brax PPO's networks and no gradient clipping, with
    :data:`PLAYGROUND_CPU`'s env count and epochs (``num_updates_per_batch``). Brax's
    trainer collects ``batch_size x num_minibatches`` unrolls per update (16 rollouts of the
    published 2048 envs); this trainer uses each rollout once, ``num_envs x unroll_length``
    transitions split into the same minibatch count. Other tasks get the default Brax preset.
    """
    from cimppo_jax.brax import playground

    settings = playground.env_settings(env)
    row = dict(_DEFAULT, backend="mjx", max_episode_steps=settings["episode_length"])
    row["action_repeat"] = settings["action_repeat"]
    if playground.task_name(env) not in playground.DM_CONTROL_TASKS:
        return row
    rl = playground.ppo_settings(env)
    row.update(
        num_envs=PLAYGROUND_CPU["num_envs"],
        unroll_length=int(rl.unroll_length),
        total_steps=int(rl.num_timesteps),
        ppo=PPOConfig(
            num_minibatches=int(rl.num_minibatches),
            num_epochs=PLAYGROUND_CPU["num_epochs"],  # rl.num_updates_per_batch: 16
            network=BRAX_PPO_NETWORK,
            normalize_obs=bool(rl.normalize_observations),
            max_grad_norm=None,
        ),
        hparams=dict(
            gamma=float(rl.discounting),
            gae_lambda=0.95,  # Brax PPO's default
            actor_lr=float(rl.learning_rate),
            critic_lr=float(rl.learning_rate),
            ent_coef=float(rl.entropy_cost),
            reward_scale=float(rl.reward_scaling),
        ),
    )
    return row


def brax_config(
    env: str,
    penalty: PenaltyConfig,
    *,
    total_steps: int | None = None,
    backend: str | None = None,
    num_eval_episodes: int = 128,
) -> TrainConfig:
    """The preset :class:`TrainConfig` of ``env`` with ``penalty``.

    A MuJoCo Playground env's preset is :func:`playground_preset`'s.

    ``backend`` replaces the preset's physics pipeline (``None``: the preset's, else
    :data:`DEFAULT_BACKEND`; docs/BENCHMARKS.md has the measurements each choice rests on).

    ``total_steps`` replaces the preset's budget (at least one update, as the Gymnasium
    presets do). The sweep's other flags are applied to the result by
    :func:`experiments.sweep.cell_config`, the same way for both backends.
    """
    preset = dict(playground_preset(env) if is_playground_env(env) else PRESETS.get(env, _DEFAULT))
    hp = Hyperparams(penalty=penalty, **preset.pop("hparams"))
    preset_backend = preset.pop("backend", DEFAULT_BACKEND)
    backend = preset_backend if backend is None else backend
    if total_steps is not None:
        preset["total_steps"] = max(int(total_steps), preset["num_envs"] * preset["unroll_length"])
    return TrainConfig(
        env=env, backend=backend, num_eval_episodes=num_eval_episodes, hparams=hp, **preset
    )
