"""Learning curves: mean and 95% band over seeds, one curve per penalty, one panel per env.

Two ways to put the seeds of a run on one x-axis: :func:`seed_curves` for an x logged at
the same values by every seed (``step``, ``update``), :func:`grid_curves` for one that
differs per seed (``episodes``), interpolated onto a common grid. :func:`draw_curves`
draws either. Figures are bare :class:`matplotlib.figure.Figure` objects (no pyplot), so
drawing works headless and leaves a notebook's backend alone.
"""

from __future__ import annotations

import math
import os

import numpy as np
from matplotlib.figure import Figure

from cimppo_jax.analysis.stats import mean_ci95

COLORS = {"cim": "tab:red", "clip": "tab:blue", "kl": "tab:green"}


def _ffill(y):
    # An update in which no episode ended logs NaN: carry the last finished episode's
    # return forward (what a "recent return" display shows).
    out = np.array(y, dtype=float)
    for i in range(1, len(out)):
        if not np.isfinite(out[i]):
            out[i] = out[i - 1]
    return out


def _smooth(y, window):
    # NaN-aware moving average over the last `window` logged points.
    out = np.full_like(y, np.nan, dtype=float)
    for i in range(len(y)):
        w = y[max(0, i - window + 1) : i + 1]
        w = w[np.isfinite(w)]
        if w.size:
            out[i] = w.mean()
    return out


def seed_curves(rows, x="step", y="episode_return", smooth=5):
    """``{(env, penalty, kernel): (xs, [S, len(xs)] values)}`` from metric rows.

    ``x`` must be logged at the same values for every seed (``step`` or ``update``); for
    curves against episodes, which differ per seed, use :func:`grid_curves`, which
    interpolates onto a common grid.
    """
    if x not in ("step", "update"):
        raise ValueError(
            f"x={x!r} is not aligned across seeds; valid choices are ['step', 'update'] "
            "(for episodes use grid_curves)"
        )
    groups = {}
    for r in rows:
        key = (r["env"], r["penalty"], r["kernel"])
        groups.setdefault(key, {}).setdefault(int(r["seed"]), []).append(
            (float(r[x]), float(r[y]) if r.get(y) not in (None, "") else np.nan)
        )
    curves = {}
    for key, by_seed in groups.items():
        xs = sorted({p[0] for pts in by_seed.values() for p in pts})
        index = {v: i for i, v in enumerate(xs)}
        mat = np.full((len(by_seed), len(xs)), np.nan)
        for s, pts in enumerate(by_seed.values()):
            for px, py in pts:
                mat[s, index[px]] = py
            mat[s] = _smooth(_ffill(mat[s]), smooth)
        curves[key] = (np.asarray(xs), mat)
    return curves


def plot_curves(rows, path, x="step", y="episode_return", title=None, smooth=5):
    """Saves a figure with one panel per env (Fig. 5 layout for the paper's four tasks)."""
    return draw_curves(seed_curves(rows, x, y, smooth), path, x=x, y=y, title=title)


def draw_curves(curves, path, x="step", y="episode_return", title=None):
    """Draws ``{(env, penalty, kernel): (xs, [S, len(xs)])}`` curves: mean and 95% band.

    One panel per env (2 x 2 for the paper's four tasks, Fig. 5), one curve per penalty.
    ``curves`` comes from :func:`seed_curves` or :func:`grid_curves`.
    """
    envs = list(dict.fromkeys(k[0] for k in curves))
    cols = max(1, min(len(envs), 2 if len(envs) == 4 else 3))
    nrows = max(1, math.ceil(len(envs) / cols))
    # A bare Figure (no pyplot): works headless and leaves a notebook's backend alone.
    fig = Figure(figsize=(5.5 * cols, 4 * nrows))
    axes = fig.subplots(nrows, cols, squeeze=False)
    if not envs:
        axes[0, 0].text(0.5, 0.5, "no episode has ended yet", ha="center", va="center")
        axes[0, 0].set_axis_off()
    for ax, env in zip(axes.flat, envs, strict=False):
        for (e, pen, kern), (xs, mat) in curves.items():
            if e != env:
                continue
            stats = [mean_ci95(mat[:, i]) for i in range(mat.shape[1])]
            mean = np.array([m for m, _ in stats])
            half = np.nan_to_num(np.array([h for _, h in stats]))
            label = f"{pen.upper()}-PPO" + (f" ({kern})" if pen == "cim" else "")
            color = COLORS.get(pen)
            ax.plot(xs, mean, label=label, color=color, marker="o" if len(xs) == 1 else None)
            ax.fill_between(xs, mean - half, mean + half, alpha=0.2, color=color)
        ax.set_title(env)
        if x == "step":
            ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        ax.set_xlabel({"step": "environment steps", "episodes": "episodes"}.get(x, x))
        ax.set_ylabel(y.replace("_", " "))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[max(1, len(envs)) :]:
        ax.set_visible(False)
    n_seeds = max((m.shape[0] for _, m in curves.values()), default=0)
    fig.suptitle(title or f"mean and 95% CI over {n_seeds} seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


# Per-update rows of a host-stepped run often hold no finished episode (one env, 32 steps
# per update in the paper preset), so each seed's curve is interpolated onto a common grid
# before the mean and band are taken.


def _float(v):
    return float(v) if v not in (None, "") else float("nan")


def grid_curves(rows, x="step", y="episode_return", points=200, window=0.02):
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
            count = np.arange(1, len(xs) + 1) - left
            mat.append(np.interp(grid, xs, (csum[1:] - csum[left]) / count))
        out[key] = (grid, np.array(mat))
    return out


def plot_grid_curves(rows, path, x="step", y="episode_return", title=None):
    """Like :func:`plot_curves`, but each seed's curve is interpolated onto a common grid
    first (:func:`grid_curves`), so ``x`` may be ``episodes``, which differ per seed."""
    return draw_curves(grid_curves(rows, x, y), path, x=x, y=y, title=title)


def episode_plots(rows, out_dir, envs):
    """``curves_episodes.png`` (return against episodes, Fig. 5's x-axis) for ``envs``.

    ``envs`` are the host-stepped (Gymnasium) tasks of the rows. When every row is one of
    them, ``curves.png`` (against steps) is redrawn with the interpolated curves, which
    have no gaps where updates saw no episode end. Returns the paths written.
    """
    envs = set(envs)
    mine = [r for r in rows if r["env"] in envs]
    if not mine or not any(r.get("episodes") not in (None, "") for r in mine):
        return []
    paths = [plot_grid_curves(mine, os.path.join(out_dir, "curves_episodes.png"), x="episodes")]
    if len(mine) == len(rows):
        paths.append(plot_grid_curves(mine, os.path.join(out_dir, "curves.png"), x="step"))
    return paths
