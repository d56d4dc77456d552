"""PPO on envpool's C++ ports of the paper's four tasks, fused in one compiled program.

envpool is optional (``pip install -e ".[envpool]"``); importing this package does not
import it, and choosing the backend without it is a one-line
:class:`~cimppo_jax.envpool.envs.EnvpoolNotInstalledError`.
"""

from cimppo_jax.envpool.envs import (
    TASKS,
    EnvpoolNotInstalledError,
    envpool_available,
    require_envpool,
)
from cimppo_jax.envpool.runner import EnvpoolBackend, run_envpool
from cimppo_jax.envpool.trainer import EnvpoolTrainConfig, EnvpoolTrainState, envpool_config

__all__ = [
    "TASKS",
    "EnvpoolBackend",
    "EnvpoolNotInstalledError",
    "EnvpoolTrainConfig",
    "EnvpoolTrainState",
    "envpool_available",
    "envpool_config",
    "require_envpool",
    "run_envpool",
]
