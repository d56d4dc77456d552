"""MuJoCo Playground envs on the fused Brax trainer (the ``playground`` extra).

Playground's envs (``mujoco_playground.registry``: the DM Control Suite's
``CartpoleSwingup``, ``CheetahRun``, ...) are MJX envs with Brax's env API, except that a
state's physics is ``data`` (an ``mjx.Data``) where Brax's is ``pipeline_state``.
:class:`PlaygroundEnv` presents one as a Brax env, so the trainer wraps it exactly as it
wraps a Brax env: blocked vmap, Brax's ``EpisodeWrapper`` (time limit, action repeat) and
the trainer's auto-reset that keeps the final observation (Playground's own
``BraxAutoResetWrapper`` overwrites it, and a time-limit bootstrap needs it).

Names: a Playground name as the registry spells it, or with the :data:`PREFIX`
(``playground:CartpoleSwingup``); the prefix is needed only for a name that is also a Brax
env's (none is today). Physics: MJX's JAX implementation (``impl="jax"``), the trainer's
``backend="mjx"``: Playground's default, ``warp``, stepped 256 envs of CartpoleSwingup
16x slower on a CPU (``python -m experiments.playground_impl``), and logs a line per kernel
module it loads. Nothing here imports Playground until an env is asked for; without the
extra, :func:`require` raises one line naming :data:`INSTALL`.
"""

from __future__ import annotations

import functools

#: The prefix that names a Playground env explicitly (``playground:CheetahRun``).
PREFIX = "playground:"
#: The command that installs the extra.
INSTALL = 'pip install -e ".[playground]" -c constraints.txt'
#: The DM Control Suite tasks of ``mujoco_playground`` 0.2 (``dm_control_suite.ALL_ENVS``):
#: recognised by name even when the extra is missing, so that selecting one says how to
#: install it; the presets (:mod:`cimppo_jax.brax.presets`) cover these.
DM_CONTROL_TASKS = (
    "AcrobotSwingup",
    "AcrobotSwingupSparse",
    "BallInCup",
    "CartpoleBalance",
    "CartpoleBalanceSparse",
    "CartpoleSwingup",
    "CartpoleSwingupSparse",
    "CheetahRun",
    "FingerSpin",
    "FingerTurnEasy",
    "FingerTurnHard",
    "FishSwim",
    "HopperHop",
    "HopperStand",
    "HumanoidStand",
    "HumanoidWalk",
    "HumanoidRun",
    "PendulumSwingup",
    "PointMass",
    "ReacherEasy",
    "ReacherHard",
    "SwimmerSwimmer6",
    "WalkerRun",
    "WalkerStand",
    "WalkerWalk",
)
#: The MJX implementation the envs are built with (see the module docstring).
IMPL = "jax"


def task_name(name: str) -> str:
    """``name`` without the :data:`PREFIX`: the registry's name."""
    return name[len(PREFIX) :] if name.startswith(PREFIX) else name


def names_playground(name: str, brax_names=()) -> bool:
    """Whether ``name`` selects a Playground env: the prefix, a DM Control task, or (with
    the extra installed) any registry name; never a name in ``brax_names``."""
    if not isinstance(name, str) or name in brax_names:
        return False
    if name.startswith(PREFIX) or name in DM_CONTROL_TASKS:
        return True
    try:
        return name in registry_names()
    except ValueError:  # the extra is missing: only the names above are known
        return False


def canonical(name: str, brax_names=()) -> str:
    """The name a run records: the registry's, keeping the :data:`PREFIX` only where that
    name is also a Brax env's (in ``brax_names``)."""
    task = task_name(name)
    return name if task in brax_names else task


def _quiet_warp():
    """Warp (imported by Playground) logs a line per kernel module it loads, at INFO; only
    its warnings and errors are kept. MJX's JAX implementation, used here, loads none, but
    a Playground module may still initialise warp."""
    try:
        import warp
    except ImportError:  # MJX's JAX implementation needs no warp
        return
    level = getattr(warp, "LOG_WARNING", None)
    if level is not None and getattr(warp.config, "log_level", level) < level:
        warp.config.log_level = level
    elif level is None and hasattr(warp.config, "quiet"):  # warp before its log levels
        warp.config.quiet = True


@functools.cache
def _registry():
    _quiet_warp()
    try:
        from mujoco_playground import registry
    except ImportError as e:
        raise ValueError(
            f"MuJoCo Playground envs need the playground extra ({e.name or e} is missing): "
            f"{INSTALL}"
        ) from None
    return registry


def require():
    """Playground's ``registry`` module; a one-line ``ValueError`` naming :data:`INSTALL`
    when the extra is not installed."""
    return _registry()


def registry_names() -> tuple[str, ...]:
    """Every env name of Playground's registry (needs the extra)."""
    return tuple(require().ALL_ENVS)


def check_name(name: str) -> str:
    """The registry's name of ``name``; a one-line ``ValueError`` when it has none."""
    task = task_name(name)
    names = registry_names()
    if task not in names:
        raise ValueError(f"unknown Playground env {task!r}; valid choices are {list(names)}")
    return task


def env_settings(name: str) -> dict:
    """``{"episode_length", "action_repeat"}`` of a task from Playground's configs: the
    task's episode length, and the action repeat of its published PPO settings (1 where
    it has none)."""
    task = check_name(name)
    reg = require()
    settings = {
        "episode_length": int(reg.get_default_config(task).episode_length),
        "action_repeat": 1,
    }
    if task in DM_CONTROL_TASKS:
        settings["action_repeat"] = int(ppo_settings(task).action_repeat)
    return settings


def ppo_settings(name: str):
    """Playground's published Brax-PPO settings of a DM Control task
    (``dm_control_suite_params.brax_ppo_config``), a ``ConfigDict``."""
    task = check_name(name)
    require()
    from mujoco_playground.config import dm_control_suite_params

    return dm_control_suite_params.brax_ppo_config(task)


def load_env(name: str):
    """The task as a Brax env (:class:`PlaygroundEnv`) on MJX's JAX implementation.

    A task whose observation is a dict (several of Playground's locomotion tasks) is a
    one-line ``ValueError``: the trainer's networks read one array.
    """
    task = check_name(name)
    env = require().load(task, config_overrides={"impl": IMPL})
    if not isinstance(env.observation_size, int):
        raise ValueError(
            f"Playground env {task!r} observes a dict {dict(env.observation_size)}; the "
            "trainer reads one observation array (the DM Control Suite's tasks have one)"
        )
    return PlaygroundEnv(env)


def _brax_base():
    from brax.envs import base

    return base


class PlaygroundEnv:
    """A Playground env with Brax's env API: ``reset(rng)`` and ``step(state, action)``
    take and return ``brax.envs.State`` (the ``mjx.Data`` as its ``pipeline_state``).

    ``observation_size``, ``action_size``, ``dt`` and ``backend`` as a Brax env has them;
    ``unwrapped`` is the Playground env and ``sys`` its model as a Brax ``System``
    (``brax.io.mjcf.load_model``), built on first use, for the HTML replay.
    """

    backend = "mjx"

    def __init__(self, env):
        self.env = env

    @staticmethod
    def _to_brax(s):
        return _brax_base().State(s.data, s.obs, s.reward, s.done, s.metrics, s.info)

    def _to_playground(self, s):
        from mujoco_playground import State

        return State(s.pipeline_state, s.obs, s.reward, s.done, s.metrics, s.info)

    def reset(self, rng):
        return self._to_brax(self.env.reset(rng))

    def step(self, state, action):
        return self._to_brax(self.env.step(self._to_playground(state), action))

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def dt(self):
        return self.env.dt

    @property
    def unwrapped(self):
        return self.env

    @functools.cached_property
    def sys(self):
        import warnings

        from brax.io import mjcf

        with warnings.catch_warnings():  # "Brax System ... not actively maintained": the
            warnings.simplefilter("ignore", UserWarning)  # replay only reads its geometry
            return mjcf.load_model(self.env.mj_model)
