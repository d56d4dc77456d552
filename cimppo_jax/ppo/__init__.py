"""The shared PPO core: configs, networks, normaliser, GAE, losses, the agent and the update.

Every trainer (``cimppo_jax.brax``, ``cimppo_jax.gym``) runs the update of
:func:`make_update`; nothing here imports an environment library.
"""

from cimppo_jax._lazy import lazy_exports

_EXPORTS = {
    "AgentParams": "cimppo_jax.ppo.agent",
    "act": "cimppo_jax.ppo.agent",
    "apply_agent": "cimppo_jax.ppo.agent",
    "init_agent": "cimppo_jax.ppo.agent",
    "make_network": "cimppo_jax.ppo.agent",
    "Hyperparams": "cimppo_jax.ppo.config",
    "PPOConfig": "cimppo_jax.ppo.config",
    "LearnerState": "cimppo_jax.ppo.update",
    "Transition": "cimppo_jax.ppo.update",
    "init_learner": "cimppo_jax.ppo.update",
    "make_update": "cimppo_jax.ppo.update",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
