"""Presets: Table III for ``paper``, the same settings for every penalty within a task."""

from __future__ import annotations

import dataclasses

import pytest

from cimppo_jax.gym.envs import PAPER_TASKS
from cimppo_jax.gym.presets import make_config


def test_paper_preset_is_table_iii():
    c = make_config("paper", "Pendulum-v0", "kl")
    assert c.env == "Pendulum-v1"
    assert (c.num_envs, c.unroll_length) == (1, 32)  # one env, BATCH = 32
    assert (c.ppo.num_epochs, c.ppo.num_minibatches) == (10, 1)  # 10 full-batch Adam steps
    h, p = c.hparams, c.hparams.penalty
    assert (h.actor_lr, h.critic_lr, h.gamma, h.gae_lambda) == (1e-4, 2e-4, 0.9, 1.0)
    assert (p.alpha, p.sigma, p.d_targ, p.init_beta, p.epsilon) == (1.0, 1.0, 0.1, 0.5, 0.2)
    assert (p.beta_min, p.beta_max) == (1e-4, 10.0)
    assert not c.ppo.normalize_advantages and not c.ppo.normalize_obs
    assert c.ppo.max_grad_norm is None and not c.ppo.normalize_reward and h.ent_coef == 0
    assert not c.ppo.network.shared_torso  # separate actor/critic: one Adam = two optimisers
    assert p.kernel == "triangular"
    assert make_config("paper", "BipedalWalkerHardcore-v3", "cim").hparams.penalty.kernel == (
        "biweight"
    )


@pytest.mark.parametrize("preset", ["paper", "tuned"])
@pytest.mark.parametrize("env", PAPER_TASKS)
def test_same_settings_for_all_penalties(preset, env):
    configs = [make_config(preset, env, pen) for pen in ("clip", "kl", "cim")]
    strip = [
        dataclasses.replace(c, hparams=c.hparams.replace(penalty=configs[0].hparams.penalty))
        for c in configs
    ]
    assert strip[0] == strip[1] == strip[2]
    assert [c.hparams.penalty.penalty for c in configs] == ["clip", "kl", "cim"]
    assert len({c.hparams.penalty.kernel for c in configs}) == 1


def test_overrides_and_budget():
    c = make_config("tuned", "LunarLanderContinuous-v2", "cim", "gaussian", total_steps=20_000)
    assert c.hparams.penalty.kernel == "gaussian"
    assert c.num_updates == 1  # 16 x 1024 steps per update, rounded down as on Brax
    c = make_config("tuned", "LunarLanderContinuous-v2", "cim", total_steps=10)
    assert c.num_updates == 1 and c.total_steps == 16 * 1024  # at least one update
    tuned = make_config("tuned", "Pendulum-v1", "clip")
    assert tuned.total_steps == 300_000 and tuned.ppo.anneal_lr and tuned.ppo.normalize_reward
    assert make_config("tuned", "Pendulum-v1", "clip", vector="async").vector == "async"
    with pytest.raises(ValueError, match="invalid preset 'fast'"):
        make_config("fast", "Pendulum-v1", "clip")
    with pytest.raises(ValueError, match="invalid penalty"):
        make_config("tuned", "Pendulum-v1", "trpo")
