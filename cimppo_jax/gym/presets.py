"""Training presets for the Gymnasium tasks: ``paper`` (Table III) and ``tuned``.

Both presets give every penalty of a task the same settings, so a comparison between
Clip-, KL- and CIM-PPO within a task changes the surrogate and nothing else. The
penalties' own constants are Table III's in both presets: ``alpha = 1`` and ``sigma = 1``
(CIM), ``d_targ = 0.1`` and initial ``beta = 0.5`` (KL, ``beta`` kept in ``[1e-4, 10]``),
``epsilon = 0.2`` (Clip). The kernel defaults to the paper's for the task (triangular for
Pendulum and LunarLander, biweight for the two Bipedal tasks).

``paper`` follows docs/PAPER.md's reading of the protocol (section 9): one env; every 32 steps,
10 full-batch Adam steps on the actor (lr 1e-4) and 10 on the critic (lr 2e-4); gamma 0.9;
advantages are discounted returns bootstrapped from the critic at the end of the window,
minus V (GAE with lambda = 1), not normalised; no observation or reward normalisation, no
gradient clipping, no entropy bonus. In the shared update the two Adam optimisers are one
Adam with a learning rate per parameter group, which is the same thing here: the actor and
critic have no shared parameters and the advantages are fixed during the epochs. The
network sizes are not given by the paper; this preset uses the tutorial's (one hidden
layer of 100 ReLU units for actor and critic).

``tuned`` uses the RL Baselines3 Zoo's PPO settings for each task (several envs, GAE,
minibatches of 64, observation and reward normalisation for the Box2D tasks), without
the zoo's state-dependent exploration for Pendulum, with reward normalisation for Pendulum
too and with learning rates annealed linearly to 0 over the run (CleanRL's default; the
zoo anneals only for BipedalWalkerHardcore). Measured on Pendulum with Clip-PPO over
3 seeds x 300k steps: annealing removed the late collapses of single seeds that the
constant rate of 1e-3 showed.
"""

from __future__ import annotations

import dataclasses

from cimppo_jax import tasks
from cimppo_jax.gym.envs import TASKS, paper_kernel, resolve_env
from cimppo_jax.gym.trainer import GymTrainConfig
from cimppo_jax.penalties.config import PenaltyConfig, check_choice
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig

PRESETS = ("paper", "tuned")

# Default budgets (env steps per seed) of the task table; ``total_steps`` overrides them.
PAPER_STEPS = tasks.column("paper_steps")
TUNED_STEPS = tasks.column("tuned_steps")
GENERIC_STEPS = 1_000_000

PAPER_PPO = PPOConfig(
    num_epochs=10,
    num_minibatches=1,
    network=NetworkConfig(actor_widths=(100,), critic_widths=(100,), activation="relu"),
    normalize_obs=False,
    normalize_advantages=False,
    max_grad_norm=None,
    adam_eps=1e-8,
)


def penalty_config(penalty: str, kernel: str) -> PenaltyConfig:
    """Table III's penalty constants."""
    return PenaltyConfig(
        penalty=penalty,
        kernel=kernel,
        alpha=1.0,
        sigma=1.0,
        epsilon=0.2,
        d_targ=0.1,
        init_beta=0.5,
        beta_min=1e-4,
        beta_max=10.0,
    )


def _zoo(num_envs, unroll_length, ppo, hparams):
    # (rollout kwargs, PPOConfig kwargs, Hyperparams kwargs) of one `tuned` task.
    ppo = dict(normalize_reward=True, anneal_lr=True, **ppo)
    return dict(num_envs=num_envs, unroll_length=unroll_length), ppo, hparams


#: The ``tuned`` preset, a row per task: ``(rollout kwargs, PPOConfig kwargs, Hyperparams
#: kwargs)``; :data:`TUNED_DEFAULT` for any other Box-action env.
TUNED = {
    # Zoo: 4 envs x 1024 steps, minibatch 64, 10 epochs, lr 1e-3, gamma 0.9, lambda 0.95.
    # The zoo's gSDE is replaced by a smaller initial std (0.5 in torque units, as SB3);
    # reward normalisation and the annealed rate steady the late phase.
    "Pendulum-v1": _zoo(
        4,
        1024,
        dict(
            num_epochs=10,
            num_minibatches=64,
            normalize_obs=False,
            network=NetworkConfig(init_log_std=-0.7),
        ),
        dict(actor_lr=1e-3, critic_lr=1e-3, gamma=0.9, gae_lambda=0.95),
    ),
    # Zoo: 16 envs x 1024 steps, minibatch 64, 4 epochs, gamma 0.999, lambda 0.98,
    # entropy 0.01, observations and rewards normalised.
    "LunarLanderContinuous-v3": _zoo(
        16,
        1024,
        dict(num_epochs=4, num_minibatches=256, normalize_obs=True),
        dict(actor_lr=3e-4, critic_lr=3e-4, gamma=0.999, gae_lambda=0.98, ent_coef=0.01),
    ),
    # Zoo: 32 envs x 2048 steps, minibatch 64, 10 epochs, lr 2.5e-4, gamma 0.999,
    # lambda 0.95, entropy 0.001, normalised. (The zoo's clip range 0.18 is not used:
    # Table III's epsilon is kept so that the penalties compare as in the paper.)
    "BipedalWalker-v3": _zoo(
        32,
        2048,
        dict(num_epochs=10, num_minibatches=1024, normalize_obs=True),
        dict(actor_lr=2.5e-4, critic_lr=2.5e-4, gamma=0.999, gae_lambda=0.95, ent_coef=0.001),
    ),
    # Zoo: 16 envs x 2048 steps, minibatch 64, 10 epochs, lr 2.5e-4 annealed,
    # gamma 0.99, lambda 0.95, entropy 0.001, normalised.
    "BipedalWalkerHardcore-v3": _zoo(
        16,
        2048,
        dict(num_epochs=10, num_minibatches=512, normalize_obs=True),
        dict(actor_lr=2.5e-4, critic_lr=2.5e-4, gamma=0.99, gae_lambda=0.95, ent_coef=0.001),
    ),
}
# Any other Box-action env: SB3's PPO defaults with 8 envs.
TUNED_DEFAULT = (
    dict(num_envs=8, unroll_length=256),
    dict(num_epochs=10, num_minibatches=32, normalize_obs=True, normalize_reward=True),
    dict(actor_lr=3e-4, critic_lr=3e-4, gamma=0.99, gae_lambda=0.95),
)


def make_config(
    preset: str,
    env: str,
    penalty: str = "cim",
    kernel: str | None = None,
    total_steps: int | None = None,
    **overrides,
) -> GymTrainConfig:
    """The :class:`GymTrainConfig` of ``preset`` for ``(env, penalty, kernel)``.

    ``kernel=None`` uses the paper's kernel for the task. ``total_steps`` replaces the
    preset's budget (rounded down to whole updates, at least one, as the Brax presets do).
    ``overrides`` replace other :class:`GymTrainConfig` fields (e.g. ``vector="async"``,
    ``num_eval_episodes``).
    """
    check_choice("preset", preset, PRESETS)
    env = resolve_env(env, notify=None)
    kernel = kernel or paper_kernel(env)
    pen = penalty_config(penalty, kernel)
    if preset == "paper":
        steps = PAPER_STEPS.get(env, GENERIC_STEPS)
        kwargs = dict(num_envs=1, unroll_length=32)
        ppo = PAPER_PPO
        hp = Hyperparams(
            actor_lr=1e-4,
            critic_lr=2e-4,
            gamma=0.9,
            gae_lambda=1.0,
            vf_coef=1.0,
            ent_coef=0.0,
            penalty=pen,
        )
    else:
        steps = TUNED_STEPS.get(env, GENERIC_STEPS)
        kwargs, ppo_kw, hp_kw = TUNED.get(env, TUNED_DEFAULT)
        ppo = PPOConfig(**ppo_kw)
        hp = Hyperparams(**hp_kw, penalty=pen)
    if total_steps is not None:
        steps = max(int(total_steps), kwargs["num_envs"] * kwargs["unroll_length"])
    config = GymTrainConfig(env=env, total_steps=steps, ppo=ppo, hparams=hp, **kwargs)
    return dataclasses.replace(config, **overrides) if overrides else config


def describe(config: GymTrainConfig) -> str:
    """A one-line summary of a config's protocol (for logs and the results table)."""
    p, h = config.ppo, config.hparams
    return (
        f"{config.env}: {config.num_envs} env(s) x {config.unroll_length} steps per update, "
        f"{p.num_epochs} epochs x {p.num_minibatches} minibatch(es), "
        f"lr {h.actor_lr:g}/{h.critic_lr:g}, gamma {h.gamma:g}, lambda {h.gae_lambda:g}, "
        f"ent {h.ent_coef:g}, obs norm {p.normalize_obs}, reward norm {p.normalize_reward}, "
        f"net {p.network.actor_widths} {p.network.activation}; "
        f"{h.penalty.penalty} ({h.penalty.kernel})"
    )


__all__ = ["PRESETS", "TASKS", "describe", "make_config", "penalty_config"]
