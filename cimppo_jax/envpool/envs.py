"""envpool's C++ ports of the paper's four tasks: ids, pool creation, the missing-envpool error.

Reset timing. An envpool env whose episode ends at step ``t`` (``terminated`` or
``truncated``, with the true final observation as ``obs``) is reset at step ``t + 1``: that
step ignores the action and returns the first observation of the next episode, reward 0,
``terminated = truncated = False`` and ``info["elapsed_step"] == 0``. It is not experience:
:func:`is_reset_step` marks it, and the trainer masks it out of the update
(:class:`~cimppo_jax.ppo.update.Transition`'s ``valid``) and of the episode bookkeeping.
Because the step that ends an episode already returns its final observation, a
time-limit truncation bootstraps from the state it ended in with no extra info field.

Actions. As on the other backends the policy acts in ``[-1, 1]^d``: a sampled action is
clipped and mapped affinely onto the task's ``Box`` bounds (:func:`to_env_action`).

envpool is an optional dependency (``pip install -e ".[envpool]"``): :func:`require_envpool`
raises :class:`EnvpoolNotInstalledError` with that line, and every entry point of this
package calls it before anything is built.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util

import jax.numpy as jnp
import numpy as np

from cimppo_jax import tasks
from cimppo_jax.validation import check_choice

INSTALL_HINT = 'pip install -e ".[envpool]"'

#: The paper's tasks by the names used across the project (configs, output folders) ->
#: envpool's task id (:data:`cimppo_jax.tasks.TASKS`' ``envpool_id``).
TASKS = {n: t.envpool_id for n, t in tasks.TASKS.items() if t.envpool_id is not None}


class EnvpoolNotInstalledError(ImportError):
    """The envpool backend was chosen and envpool is not installed (one line: the fix)."""


def envpool_available() -> bool:
    """Whether ``import envpool`` would find the package (nothing is imported)."""
    return importlib.util.find_spec("envpool") is not None


def require_envpool():
    """Imports envpool, or raises :class:`EnvpoolNotInstalledError` naming the fix."""
    if not envpool_available():
        raise EnvpoolNotInstalledError(
            f"the envpool backend needs the envpool package, which is not installed: {INSTALL_HINT}"
        )
    import envpool

    return envpool


def check_env(name: str) -> str:
    """``name`` if it is one of :data:`TASKS`; ``ValueError`` listing them otherwise."""
    check_choice("env", name, tuple(TASKS))
    return name


@dataclasses.dataclass(frozen=True)
class PoolSpec:
    """Sizes, action bounds and time limit of a task as envpool builds it."""

    obs_size: int
    action_dim: int
    action_low: tuple
    action_high: tuple
    max_episode_steps: int


@functools.cache
def pool_spec(name: str, max_episode_steps: int | None = None) -> PoolSpec:
    """The :class:`PoolSpec` of ``name`` (read from a one-env pool, cached)."""
    pool = make_pool(name, 1, [0], max_episode_steps)
    try:
        obs, act = pool.observation_space, pool.action_space
        limit = int(pool.spec.config.max_episode_steps)
    finally:
        pool.close()
    return PoolSpec(
        obs.shape[0],
        act.shape[0],
        tuple(np.asarray(act.low, np.float64)),
        tuple(np.asarray(act.high, np.float64)),
        limit,
    )


def make_pool(
    name: str,
    num_envs: int,
    env_seeds,
    max_episode_steps: int | None = None,
    num_threads: int | None = None,
):
    """A synchronous Gymnasium-style envpool of ``num_envs`` envs of task ``name``.

    ``env_seeds``: one seed per env (``num_envs`` ints; see
    :func:`cimppo_jax.ppo.rows.sub_env_seeds`), reduced to 31 bits for envpool's ``int``.
    ``max_episode_steps``: the time limit (``None``: the task's own); ``num_threads``:
    envpool's worker threads (``None``: its default). The results do not depend on it.
    """
    envpool = require_envpool()
    check_env(name)
    kwargs = dict(
        env_type="gymnasium",
        num_envs=num_envs,
        batch_size=num_envs,
        env_seed=[int(s) & 0x7FFFFFFF for s in env_seeds],
    )
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(max_episode_steps)
    if num_threads is not None:
        kwargs["num_threads"] = int(num_threads)
    return envpool.make(TASKS[name], **kwargs)


def is_reset_step(info):
    """``True`` where a step was envpool's delayed reset (not experience; module docstring)."""
    return info["elapsed_step"] == 0


def to_env_action(action, low, high):
    """Clips a policy action to ``[-1, 1]`` and maps it onto ``[low, high]`` (in JAX)."""
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    return low + (jnp.clip(action, -1.0, 1.0) + 1.0) * 0.5 * (high - low)
