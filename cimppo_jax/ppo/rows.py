"""The rows of a run, shared by both runners: seeds x grid points, their keys and ids.

A run trains ``len(points) x len(seeds)`` rows in one program, point-major: row
``p * S + s`` is grid point ``p`` with seed ``s``, and its PRNG key is its seed's (common
random numbers across points); :func:`sub_env_seeds` seeds a row's envs from its seed.
Nothing here imports Brax, Gymnasium or envpool.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from cimppo_jax.penalties.switch import member_name
from cimppo_jax.ppo.config import Hyperparams
from cimppo_jax.ppo.grid import grid_points, stack_hparams

#: The PPO losses that must stay finite (episode statistics may legitimately be NaN: no
#: episode ended during the rollout).
GUARDED_METRICS = ("policy_loss", "value_loss", "entropy", "approx_kl")
#: Shown on the progress bar: the mean return of the episodes that ended.
PROGRESS_METRIC = "episode_return"


def seed_keys(seeds: Sequence[int]) -> jax.Array:
    """One PRNG key per seed, stacked: ``[S, 2]``."""
    return jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])


def map_rows(fn, keys: jax.Array, hparams, stacked: bool):
    """``fn(key, hparams)`` of every row, stacked: ``jax.lax.map``, not ``jax.vmap``.

    A loop over the rows inside one program, so that nothing in ``fn`` gets a batch
    dimension: an init's orthogonal layers are QR factorisations, and jaxlib's batched
    LAPACK QR can deadlock XLA's CPU thread pool (docs/RELIABILITY.md, "What hangs XLA's
    CPU runtime"). ``stacked``: ``hparams`` has a row axis (a grid), else it is shared.
    Each row equals ``fn`` of that row alone, bit for bit.
    """
    if stacked:
        return jax.lax.map(lambda row: fn(*row), (keys, hparams))
    return jax.lax.map(lambda key: fn(key, hparams), keys)


def sub_env_seeds(seeds, num_envs: int, epoch: int = 0, stream: int = 0) -> list[int]:
    """Reset seeds of the ``len(seeds) x num_envs`` sub-envs, seed-major.

    Depends on each seed's value (not its position), the sub-env index, ``epoch`` (for
    training: the update count at which the envs were started) and ``stream`` (training,
    evaluation, video), so equal seeds see equal envs and the streams never overlap.
    """
    out = []
    for seed in seeds:
        for i in range(num_envs):
            ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, i, int(epoch), int(stream)])
            out.append(int(ss.generate_state(1)[0]))
    return out


def default_ids(config) -> dict:
    """A run's identifying columns: its env, penalty and kernel (the checkpoint's name);
    a switched penalty's run is labelled with its member."""
    pen = config.hparams.penalty
    return {"env": config.env, "penalty": member_name(pen), "kernel": pen.kernel}


@dataclasses.dataclass(frozen=True)
class GridRows:
    """The rows of ``seeds`` x ``grid`` (see :func:`grid_rows`).

    Attributes:
      points: the grid points, ``[{}]`` without a grid.
      seeds: each row's seed, point-major (``seeds * len(points)``).
      columns: a value per row for each swept field (``{}`` without a grid).
      hparams: the rows' hyper-parameters: stacked over rows with a grid, else unchanged.
      stacked: whether ``hparams`` has a row axis.
    """

    points: list[dict[str, float]]
    seeds: list[int]
    columns: dict[str, np.ndarray]
    hparams: Hyperparams
    stacked: bool


def grid_rows(
    hparams: Hyperparams, seeds: Sequence[int], grid: Mapping[str, Sequence[float]] | None = None
) -> GridRows:
    """Every grid point x seed as a row; validates the seeds and the grid first."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("need at least one seed")
    points = grid_points(grid) if grid else [{}]
    per_row = [p for p in points for _ in seeds]
    return GridRows(
        points=points,
        seeds=seeds * len(points),
        columns={n: np.asarray([p[n] for p in per_row]) for n in points[0]},
        hparams=stack_hparams(hparams, per_row) if grid else hparams,
        stacked=bool(grid),
    )
