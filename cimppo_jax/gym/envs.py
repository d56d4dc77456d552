"""The paper's Gymnasium tasks, their ids then and now, and vector-env construction.

Episode boundaries. Gymnasium 1.x vector envs auto-reset by default in ``NEXT_STEP``
mode: the step after an episode ends returns the reset observation with a dummy reward of
0 and no action taken, a transition that never happened. This module builds vector envs in
``SAME_STEP`` mode instead: the step that ends an episode returns the real reward, the
reset observation as ``obs`` and the true final observation in ``info["final_obs"]``.
:func:`true_next_obs` puts that final observation back, so a collected transition is
always ``(s_t, a_t, r_t, s'_t)`` of one real step, and a time-limit truncation bootstraps
from the state it ended in.

Actions. The policy acts in ``[-1, 1]^d`` for every task (as in the Brax trainer): a sampled
action is clipped to ``[-1, 1]`` and mapped affinely onto the env's ``Box`` bounds
(:func:`to_env_action`). The log-probabilities are those of the unclipped sample.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping
from types import MappingProxyType

import gymnasium as gym
import numpy as np

from cimppo_jax import tasks
from cimppo_jax.validation import check_choice

AUTORESET = gym.vector.AutoresetMode.SAME_STEP


#: The paper's tasks, ``name -> TaskInfo`` (:data:`cimppo_jax.tasks.TASKS`, the rows with
#: a paper id): their Gymnasium ids and arguments, paper ids, kernels and dimensions.
TASKS = {n: t for n, t in tasks.TASKS.items() if t.paper_id is not None}
PAPER_TASKS = tuple(TASKS)
PAPER_ALIAS = "paper"
PAPER_IDS = {t.paper_id: t.name for t in TASKS.values()}
DEFAULT_KERNEL = "gaussian"


def resolve_env(name: str, notify=print) -> str:
    """The name this package uses for ``name``: a paper id becomes its current id.

    Accepts the four task names, the paper's ids (``Pendulum-v0``,
    ``LunarLanderContinuous-v2``, ...; mapped with a one-line ``notify`` notice), and any
    other registered Gymnasium id (used as is; it must have a ``Box`` action space).
    Raises ``ValueError`` naming the valid choices otherwise.
    """
    if name in TASKS:
        return name
    if name in PAPER_IDS:
        task = TASKS[PAPER_IDS[name]]
        if notify is not None:
            kw = ", ".join(f"{k}={v}" for k, v in task.gym_kwargs)
            made = f"{task.gym_id}({kw})" if kw else task.gym_id
            notify(f"note: paper env id {name!r} is {task.name!r} in Gymnasium 1.x ({made})")
        return task.name
    if isinstance(name, str) and name in gym.envs.registry:
        return name
    raise ValueError(
        f"invalid env {name!r}; valid choices are {list(TASKS)}, the paper's ids "
        f"{list(PAPER_IDS)}, {PAPER_ALIAS!r} (all four) or another registered Gymnasium id"
    )


def expand_envs(names, notify=print) -> list[str]:
    """Resolves a list of env names; ``"paper"`` expands to the four paper tasks."""
    if isinstance(names, str):
        names = [names]
    out = []
    for name in names:
        for resolved in PAPER_TASKS if name == PAPER_ALIAS else (resolve_env(name, notify),):
            if resolved not in out:
                out.append(resolved)
    return out


def is_gym_env(name: str) -> bool:
    """True if :func:`resolve_env` accepts ``name`` (or it is ``"paper"``)."""
    try:
        expand_envs(name, notify=None)
    except ValueError:
        return False
    return True


def paper_kernel(name: str) -> str:
    """The paper's CIM kernel for a task (``"gaussian"`` for an env outside the paper)."""
    name = resolve_env(name, notify=None)
    return TASKS[name].paper_kernel if name in TASKS else DEFAULT_KERNEL


def _make_args(name: str, max_episode_steps: int | None = None, **kwargs):
    # (gym id, kwargs) for ``gymnasium.make``: the task's kwargs added.
    name = resolve_env(name, notify=None)
    if name in TASKS:
        task = TASKS[name]
        kwargs = {**dict(task.gym_kwargs), **kwargs}
        name = task.gym_id
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = max_episode_steps
    return name, kwargs


def make_env(name: str, max_episode_steps: int | None = None, **kwargs) -> gym.Env:
    """``gymnasium.make`` for a task name (the paper's kwargs added), one env.

    An env whose optional dependencies are missing (Gymnasium's MuJoCo tasks need
    ``gymnasium[mujoco]``) is a one-line ``ValueError`` naming the missing module.
    """
    gym_id, kwargs = _make_args(name, max_episode_steps, **kwargs)
    try:
        return gym.make(gym_id, **kwargs)
    except (ImportError, gym.error.DependencyNotInstalled) as e:
        missing = getattr(e, "name", None) or str(e).strip().splitlines()[0]
        entry = gym.envs.registry[gym_id].entry_point
        parts = entry.split(":")[0].split(".") if isinstance(entry, str) else []
        fix = (
            f"pip install 'gymnasium[{parts[2]}]'"
            if parts[:2] == ["gymnasium", "envs"] and len(parts) > 2
            else "install the package that provides it"
        )
        msg = f"env {name!r} cannot be made: {missing!r} is not installed; {fix}"
        raise ValueError(msg) from None


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """What the learner needs to know about an env: sizes and action bounds."""

    obs_size: int
    action_dim: int
    action_low: tuple
    action_high: tuple


def env_spec(name: str, max_episode_steps: int | None = None) -> EnvSpec:
    """Sizes and bounds of ``name``; ``ValueError`` unless it has a 1-D ``Box`` action space."""
    env = make_env(name, max_episode_steps)
    try:
        obs_space, act_space = env.observation_space, env.action_space
    finally:
        env.close()
    if not isinstance(act_space, gym.spaces.Box) or len(act_space.shape) != 1:
        raise ValueError(f"env {name!r} needs a 1-D Box action space, got {act_space}")
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"env {name!r} needs a 1-D Box observation space, got {obs_space}")
    low, high = act_space.low.astype(np.float64), act_space.high.astype(np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError(f"env {name!r} has unbounded actions {act_space}; need finite bounds")
    return EnvSpec(obs_space.shape[0], act_space.shape[0], tuple(low), tuple(high))


def _sync_vector_env(fns) -> gym.vector.VectorEnv:
    return gym.vector.SyncVectorEnv(fns, autoreset_mode=AUTORESET, copy=False)


def _async_vector_env(fns) -> gym.vector.VectorEnv:
    # Spawned, not forked: forking a process that runs JAX's threads can deadlock.
    return gym.vector.AsyncVectorEnv(fns, autoreset_mode=AUTORESET, copy=False, context="spawn")


_VECTOR_MODES: dict[str, Callable] = {"sync": _sync_vector_env, "async": _async_vector_env}

#: How the host steps its envs, by name: ``name -> factory(env constructors) -> VectorEnv``
#: (a live, read-only view; add one with :func:`register_vector_mode`). "Backend" in this
#: project means a trainer (``brax``, ``gym``, ``envpool``); these are its vector modes.
VECTOR_MODES: Mapping[str, Callable] = MappingProxyType(_VECTOR_MODES)


def register_vector_mode(name: str, factory: Callable, *, replace: bool = False) -> None:
    """Adds a vector mode: ``factory(fns) -> VectorEnv`` over env constructors ``fns``.

    The vector env must auto-reset in ``SAME_STEP`` mode (:func:`check_autoreset`).
    """
    if name in _VECTOR_MODES and not replace:
        raise ValueError(f"vector mode {name!r} is already registered; pass replace=True")
    _VECTOR_MODES[name] = factory


def make_vector_env(
    name: str,
    num_envs: int,
    vector: str = "sync",
    max_episode_steps: int | None = None,
    **kwargs,
) -> gym.vector.VectorEnv:
    """``num_envs`` copies of ``name`` in one vector env with ``SAME_STEP`` auto-reset.

    ``vector`` names a mode of :data:`VECTOR_MODES`: ``"sync"`` steps the envs in
    this process, ``"async"`` in worker processes (worth it for the slower Box2D tasks when
    there are spare cores). The async workers are spawned, not forked, and only import
    Gymnasium: as with any spawned ``multiprocessing``, the calling script needs an
    ``if __name__ == "__main__"`` guard, and an env registered at run time (not by an
    importable module) is sync-only.
    """
    check_choice("vector", vector, tuple(VECTOR_MODES))
    gym_id, kw = _make_args(name, max_episode_steps, **kwargs)
    fns = [functools.partial(gym.make, gym_id, **kw) for _ in range(num_envs)]
    return VECTOR_MODES[vector](fns)


def check_autoreset(envs: gym.vector.VectorEnv) -> None:
    """Raises ``ValueError`` unless ``envs`` auto-resets in ``SAME_STEP`` mode."""
    mode = envs.metadata.get("autoreset_mode", getattr(envs, "autoreset_mode", None))
    if mode != AUTORESET:
        raise ValueError(
            f"vector env autoreset_mode is {mode}; this host loop needs {AUTORESET} "
            "(NEXT_STEP would insert a dummy reset transition after every episode end)"
        )


def true_next_obs(next_obs, terminated, truncated, infos, out=None):
    """``next_obs`` with each finished sub-env's row replaced by ``infos["final_obs"]``.

    In ``SAME_STEP`` mode the vector env already returns the reset observation for a
    sub-env whose episode just ended; the transition's next state is the final one.
    """
    out = np.array(next_obs, copy=True) if out is None else out
    if out is not next_obs:
        np.copyto(out, next_obs)
    done = np.flatnonzero(np.logical_or(terminated, truncated))
    if done.size:
        final = infos["final_obs"]
        for i in done:
            out[i] = final[i]
    return out


def to_env_action(action, low, high):
    """Clips a policy action to ``[-1, 1]`` and maps it onto ``[low, high]``."""
    a = np.clip(action, -1.0, 1.0)
    return low + (a + 1.0) * 0.5 * (high - low)
