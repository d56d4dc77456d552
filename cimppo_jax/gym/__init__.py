"""PPO on Gymnasium (Box2D and classic-control) tasks: a host loop around the shared update."""

from cimppo_jax.gym.envs import (
    PAPER_ALIAS,
    PAPER_TASKS,
    TASKS,
    expand_envs,
    is_gym_env,
    make_env,
    make_vector_env,
    paper_kernel,
    resolve_env,
)
from cimppo_jax.gym.trainer import GymTrainConfig, GymTrainer, GymTrainState

__all__ = [
    "PAPER_ALIAS",
    "PAPER_TASKS",
    "TASKS",
    "GymTrainConfig",
    "GymTrainState",
    "GymTrainer",
    "expand_envs",
    "is_gym_env",
    "make_env",
    "make_vector_env",
    "paper_kernel",
    "resolve_env",
]
