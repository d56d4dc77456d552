"""Data-parallel training over the devices of a mesh, with JAX's own SPMD partitioner.

The fused trainer's step is one program over the whole batch. To spread it over several
devices (GPUs of a node, a TPU slice, or forced CPU host devices) nothing in it changes:
its inputs are *placed* on a one-axis :class:`jax.sharding.Mesh` and ``jax.jit`` partitions
the program (GSPMD). Two placements:

* ``"envs"``: the environments (and everything per env in the state: Brax states,
  episode accumulators, the reward normaliser's return accumulator) are split over the
  devices; parameters, optimiser state and statistics are replicated. Env stepping and the
  rollout run where their envs live; the update's gradients, metrics, KL-PPO's
  post-update KL and the normalisers' statistics are reduced over the whole batch by the
  collectives XLA inserts, so every device holds identical parameters and a run on D
  devices computes the same numbers as on one (to float summation order).
* ``"seeds"``: the stacked seeds (and grid points) of a sweep are split over the devices;
  each device trains whole runs, with no communication at all.

With several processes (``jax.distributed.initialize``, see docs/SCALING.md) the same
placement spans the devices of every process.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

MESH_AXIS = "devices"
PLACEMENTS = ("envs", "seeds")


def make_mesh(devices: int | None = None) -> Mesh:
    """A one-axis mesh over the first ``devices`` devices (default: all of them)."""
    available = jax.devices()
    n = len(available) if devices is None else devices
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= len(available):
        raise ValueError(
            f"invalid devices {devices!r}; valid choices are 1 to {len(available)} "
            f"(the {jax.default_backend()} devices this process sees)"
        )
    return Mesh(np.asarray(available[:n]), (MESH_AXIS,))


def check_placement(placement: str) -> None:
    if placement not in PLACEMENTS:
        raise ValueError(f"invalid placement {placement!r}; valid choices are {list(PLACEMENTS)}")


def check_divides(placement: str, num_seeds: int, num_envs: int, num_devices: int) -> None:
    """One-line ``ValueError`` unless the placed axis divides evenly over the devices."""
    check_placement(placement)
    size, what = (num_envs, "num_envs") if placement == "envs" else (num_seeds, "seeds")
    if size % num_devices:
        raise ValueError(
            f"{what}={size} does not divide over {num_devices} devices; choose a multiple "
            f"of {num_devices} or another device count"
        )


def replicated(mesh: Mesh) -> NamedSharding:
    """Every device holds the whole array."""
    return NamedSharding(mesh, P())


def train_state_sharding(state, mesh: Mesh, placement: str = "envs"):
    """A sharding for every leaf of a seed-stacked :class:`TrainState` ``[S, ...]``.

    ``"envs"`` splits axis 1 (the env axis) of the per-env leaves; ``"seeds"`` splits
    axis 0 of every leaf. Everything else is replicated.
    """
    check_placement(placement)
    if placement == "seeds":
        return jax.tree.map(lambda _: NamedSharding(mesh, P(MESH_AXIS)), state)
    rep = replicated(mesh)
    per_env = NamedSharding(mesh, P(None, MESH_AXIS))
    sharding = jax.tree.map(lambda _: rep, state)
    learner = sharding.learner.replace(return_acc=per_env)
    return sharding.replace(
        learner=learner,
        env_state=jax.tree.map(lambda _: per_env, state.env_state),
        episode_return=per_env,
        episode_length=per_env,
    )


def seed_sharding(mesh: Mesh, placement: str) -> NamedSharding:
    """For arrays stacked over seeds ``[S, ...]``: split over the mesh for ``"seeds"``."""
    check_placement(placement)
    return NamedSharding(mesh, P(MESH_AXIS) if placement == "seeds" else P())


#: Environment variables read by :func:`initialize_distributed` when no argument is given.
DISTRIBUTED_ENV = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")


def initialize_distributed(coordinator_address=None, num_processes=None, process_id=None):
    """Joins a multi-process (multi-host) job with ``jax.distributed.initialize``.

    Arguments default to the environment variables of :data:`DISTRIBUTED_ENV`; with none
    of them set this does nothing and returns ``False`` (a single-process run). On CPU the
    processes talk through gloo collectives. After it, ``jax.devices()`` lists the devices
    of every process and :func:`make_mesh` spans them; each process runs the same program
    (the seeds' keys are the same everywhere, so no per-process key is needed), and only
    process 0 writes logs (orbax writes checkpoints from all of them together).
    """
    env = dict(zip(DISTRIBUTED_ENV, (coordinator_address, num_processes, process_id), strict=True))
    for name in DISTRIBUTED_ENV:
        if env[name] is None and os.environ.get(name):
            env[name] = os.environ[name]
    if all(v is None for v in env.values()):
        return False
    missing = [name for name, v in env.items() if v is None]
    if missing:
        raise ValueError(
            f"a multi-process run needs all of {list(DISTRIBUTED_ENV)}; missing {missing}"
        )
    if jax.config.jax_platforms in (None, "", "cpu") or jax.config.jax_platforms.startswith("cpu"):
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=str(env["JAX_COORDINATOR_ADDRESS"]),
        num_processes=int(env["JAX_NUM_PROCESSES"]),
        process_id=int(env["JAX_PROCESS_ID"]),
    )
    return True


def _is_local(x) -> bool:
    return not isinstance(x, jax.Array) or x.is_fully_addressable


def process_local_env(env):
    """Moves a Brax env's system onto this process's devices (a multi-process job only).

    Brax builds every env's ``System`` with ``mjx.put_model``, which places the MuJoCo
    model on ``jax.devices()[0]``: in a multi-process job that is process 0's device, so in
    every other process those arrays hold no data and a program that closes over them
    (e.g. ``env.dt``) cannot compile ("Closing over jax.Array that spans non-addressable
    devices"). Such leaves are rebuilt from the system's own ``mj_model`` on this process's
    first device; leaves the env set itself (e.g. a replaced ``opt.timestep``) are already
    local and kept. ``env`` (unwrapped) is changed in place and returned. One process: a
    no-op.
    """
    if jax.process_count() == 1 or all(map(_is_local, jax.tree.leaves(env.sys))):
        return env
    from mujoco import mjx

    fresh = mjx.put_model(env.sys.mj_model, device=jax.local_devices()[0])
    fields = {}
    for name, value in vars(fresh).items():
        old = getattr(env.sys, name)
        if not all(map(_is_local, jax.tree.leaves(old))):
            fields[name] = jax.tree.map(lambda o, f: o if _is_local(o) else f, old, value)
    env.sys = env.sys.replace(**fields)
    remote = [
        jax.tree_util.keystr(path)
        for path, leaf in jax.tree_util.tree_leaves_with_path(vars(env))
        if not _is_local(leaf)
    ]
    if remote:
        raise ValueError(
            f"env {type(env).__name__} keeps arrays on another process's device after "
            f"rebuilding its system: {remote[:5]}; build them from host (NumPy) values"
        )
    return env


def to_host(tree):
    """NumPy copies of a pytree's arrays, also of global arrays of a multi-process job.

    A replicated array is read from this process's copy; a sharded one is gathered from
    every process (``multihost_utils.process_allgather``).
    """
    from jax.experimental import multihost_utils

    def get(x):
        if not isinstance(x, jax.Array) or x.is_fully_addressable:
            return np.asarray(x)
        if x.sharding.is_fully_replicated:
            return np.asarray(x.addressable_shards[0].data)
        return np.asarray(multihost_utils.process_allgather(x, tiled=True))

    return jax.tree.map(get, tree)
