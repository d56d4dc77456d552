"""PPO training: the shared update step, the fused Brax trainer and its runner."""

from cimppo_jax.ppo.agent import AgentParams, act, apply_agent, init_agent, make_network
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.update import LearnerState, Transition, init_learner, make_update

__all__ = [
    "AgentParams",
    "Hyperparams",
    "LearnerState",
    "PPOConfig",
    "Transition",
    "act",
    "apply_agent",
    "init_agent",
    "init_learner",
    "make_network",
    "make_update",
]
