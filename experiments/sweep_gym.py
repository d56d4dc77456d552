"""The Gymnasium part of ``python -m experiments.sweep``: the paper's four Box2D/classic tasks.

:mod:`experiments.sweep` calls the hooks below for every env name it does not know as a
Brax env. A Gymnasium run uses the same flags, files and bookkeeping as a Brax run; the
training settings come from ``--preset`` (``tuned`` or ``paper``, see
:mod:`cimppo_jax.gym.presets`), the penalty's constants from the sweep's penalty flags
(whose defaults are Table III's), and ``--kernel`` defaults to the paper's kernel for the
task.

Extra flags: ``--gym-vector sync|async`` (how the host steps the envs), ``--eval-episodes``
(deterministic episodes per evaluation and seed) and ``--video`` (a GIF of one episode of
the first seed at the end of each run, in ``<out>/videos/``).
"""

from __future__ import annotations

import os

import numpy as np

from cimppo_jax.gym.envs import PAPER_ALIAS, PAPER_TASKS, VECTOR_MODES, expand_envs, is_gym_env
from cimppo_jax.gym.envs import paper_kernel as _paper_kernel
from cimppo_jax.gym.presets import make_config


def add_arguments(parser) -> None:
    g = parser.add_argument_group("Gymnasium tasks")
    g.add_argument(
        "--gym-vector",
        default="sync",
        choices=list(VECTOR_MODES),
        help="step the Gymnasium envs in this process (sync) or in worker processes (async)",
    )
    g.add_argument(
        "--eval-episodes",
        type=int,
        default=10,
        help="deterministic episodes per evaluation and seed (Gymnasium tasks)",
    )
    g.add_argument(
        "--video",
        action="store_true",
        help="save a GIF of one deterministic episode per run in <out>/videos/",
    )


def task_names() -> list[str]:
    return list(PAPER_TASKS)


def expand_env(name: str) -> list[str]:
    """The Gymnasium tasks ``name`` stands for (``[]`` if it is not one).

    A paper id is mapped to its current id with a one-line notice; ``"paper"`` is all four.
    """
    if name != PAPER_ALIAS and not is_gym_env(name):
        return []
    return expand_envs([name])


def default_kernel(env: str) -> str:
    return _paper_kernel(env)


def gym_config(args, env, penalty, kernel):
    """The :class:`GymTrainConfig` of one sweep cell."""
    from experiments.sweep import penalty_config  # circular at import time

    config = make_config(args.preset, env, penalty, kernel, total_steps=args.total_steps)
    changes = {"vector": args.gym_vector, "num_eval_episodes": args.eval_episodes}
    if args.num_envs is not None or args.unroll_length is not None:
        num_envs = args.num_envs or config.num_envs
        unroll = args.unroll_length or config.unroll_length
        # Keep the preset's minibatch size (one full batch for the paper preset).
        per_mb = config.steps_per_update // config.ppo.num_minibatches
        batch = num_envs * unroll
        num_mb = 1 if config.ppo.num_minibatches == 1 else max(1, batch // per_mb)
        if batch % num_mb:
            raise ValueError(
                f"--num-envs {num_envs} x --unroll-length {unroll} = {batch} is not a multiple "
                f"of the preset's minibatch size {per_mb}"
            )
        changes.update(num_envs=num_envs, unroll_length=unroll,
                       ppo=_replace(config.ppo, num_minibatches=num_mb))  # fmt: skip
        changes["total_steps"] = max(config.total_steps, batch)
    config = config.replace(**changes)
    penalty = penalty_config(args, penalty, kernel)
    return config.replace(hparams=config.hparams.replace(penalty=penalty))


def _replace(obj, **kw):
    import dataclasses

    return dataclasses.replace(obj, **kw)


def run_cell(args, env, penalty, kernel, out_dir):
    from cimppo_jax.gym.runner import run_gym
    from experiments.sweep import run_options

    config = gym_config(args, env, penalty, kernel)
    seeds = range(args.seed_offset, args.seed_offset + args.seeds)
    video = None
    if args.video:
        os.makedirs(os.path.join(out_dir, "videos"), exist_ok=True)
        video = os.path.join(out_dir, "videos", f"{env}_{penalty}_{kernel}.gif")
    return run_gym(config, seeds, out_dir=out_dir, resume=args.resume,
                   ids={"env": env, "penalty": penalty, "kernel": kernel},
                   options=run_options(args, config.num_updates), video_path=video)  # fmt: skip


# ---------------------------------------------------------------------------------------
# Curves. Per-update rows of a Gymnasium run often hold no finished episode (one env, 32
# steps per update in the paper preset), so each seed's curve is interpolated onto a
# common grid before the mean and band are taken.


def _float(v):
    return float(v) if v not in (None, "") else float("nan")


def seed_curves(rows, x="step", y="episode_return", points=200, window=0.02):
    """``{(env, penalty, kernel): (grid, [S, points])}``: per-seed curves on a common grid.

    Each seed's points with a finite ``y`` are smoothed by a moving average over
    ``window`` of the x-range, then interpolated onto ``points`` x values up to the
    smallest final x over seeds (so that every grid point has every seed).
    """
    groups = {}
    for r in rows:
        key = (r["env"], r["penalty"], r["kernel"])
        groups.setdefault(key, {}).setdefault(int(r["seed"]), []).append(
            (_float(r.get(x)), _float(r.get(y)))
        )
    out = {}
    for key, by_seed in groups.items():
        series = []
        for pts in by_seed.values():
            a = np.array(sorted(pts))
            a = a[np.isfinite(a).all(axis=1)]
            if len(a):
                series.append(a)
        if not series:
            continue
        hi = min(s[-1, 0] for s in series)
        lo = max(s[0, 0] for s in series)
        if not hi > lo:  # a single common point (e.g. one episode so far)
            hi = lo = max(s[-1, 0] for s in series)
        grid = np.linspace(lo, hi, points if hi > lo else 1)
        width = window * (hi - lo)
        mat = []
        for s in series:
            xs, ys = s[:, 0], s[:, 1]
            csum = np.concatenate([[0.0], np.cumsum(ys)])
            left = np.searchsorted(xs, xs - width, side="left")
            smooth = (csum[np.arange(1, len(xs) + 1)] - csum[left]) / (np.arange(1, len(xs) + 1)
                                                                         - left)  # fmt: skip
            mat.append(np.interp(grid, xs, smooth))
        out[key] = (grid, np.array(mat))
    return out


def plot_curves(rows, path, x="step", y="episode_return", title=None):
    """One panel per task (Fig. 5's 2 x 2 for the paper's four), one curve per penalty.

    Like :func:`experiments.plots.plot_curves`, but each seed's curve is interpolated onto
    a common grid first, so ``x`` may be ``episodes``, which differ per seed.
    """
    from experiments.plots import draw_curves

    return draw_curves(seed_curves(rows, x, y), path, x=x, y=y, title=title)


def extra_plots(rows, out_dir):
    """``curves_episodes.png`` (return against episodes, Fig. 5's x-axis) for the Gym tasks.

    When every row is a Gymnasium task, ``curves.png`` (against steps) is redrawn with the
    interpolated curves, which have no gaps where updates saw no episode end.
    """
    gym_rows = [r for r in rows if is_gym_env(r["env"])]
    if not gym_rows:
        return
    plot_curves(gym_rows, os.path.join(out_dir, "curves_episodes.png"), x="episodes")
    if len(gym_rows) == len(rows):
        plot_curves(gym_rows, os.path.join(out_dir, "curves.png"), x="step")
