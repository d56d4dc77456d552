"""A short Pendulum run of the ``tuned`` preset learns beyond a random policy."""

from __future__ import annotations

import numpy as np

from cimppo_jax.gym.presets import make_config
from cimppo_jax.gym.trainer import GymTrainer

RANDOM_POLICY = -1200.0  # Pendulum-v1 returns of a random / untrained policy: -1100..-1500


def test_tuned_pendulum_learns():
    config = make_config("tuned", "Pendulum-v1", "clip", total_steps=12 * 4096)
    trainer = GymTrainer(config, seeds=[0])
    state = trainer.init_state()
    first = None
    for _ in range(config.num_updates):
        state, metrics = trainer.train_step(state)
        first = metrics["episode_return"][0] if first is None else first
    returns, _ = trainer.evaluate(state.learner.params, num_episodes=5)
    trainer.close()
    assert first < -1000  # it started at the random level
    assert np.mean(returns) > -900, returns
