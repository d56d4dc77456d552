"""Learning curves: mean and 95% band over seeds, one curve per penalty, one panel per env.

Two ways to put the seeds of a run on one x-axis: :func:`seed_curves` for an x logged at
the same values by every seed (``step``, ``update``), :func:`grid_curves` for one that
differs per seed (``episodes``), interpolated onto a common grid. :func:`eval_curves` gives
the deterministic evaluation returns (the number the tables report) where they were taken,
neither carried forward nor smoothed. :func:`draw_curves` draws any of them, the evaluation
panels beside the training ones when given both (:func:`plot_curves` does by default).

What a band shows: the Student-t 95% band of the mean, clipped at each x to the min and
max of the seeds' values there (a mean's interval reaching past every seed, e.g. above a
task's maximum return, is a return no seed had). Below :data:`MIN_BAND_SEEDS` seeds the
band says little, so each seed is drawn as a thin line beside the mean instead.

Figures are bare :class:`matplotlib.figure.Figure` objects (no pyplot), so drawing works
headless and leaves a notebook's backend alone.
"""

from __future__ import annotations

import math
import os

import numpy as np
from matplotlib.figure import Figure

from cimppo_jax.analysis.grouping import cell_key, key_point, point_label
from cimppo_jax.analysis.stats import mean_ci95

COLORS = {"cim": "tab:red", "clip": "tab:blue", "kl": "tab:green"}

#: Fewer seeds than this: per-seed lines instead of a band.
MIN_BAND_SEEDS = 5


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


def seed_curves(rows, x="step", y="episode_return", smooth=5, swept=()):
    """``{(env, penalty, kernel): (xs, [S, len(xs)] values)}`` from metric rows.

    ``x`` must be logged at the same values for every seed (``step`` or ``update``); for
    curves against episodes, which differ per seed, use :func:`grid_curves`, which
    interpolates onto a common grid. ``swept``: the fields of a hyper-parameter grid,
    whose every point is a curve of its own, keyed ``(env, penalty, kernel, point)``
    (:mod:`cimppo_jax.analysis.grouping`); the same holds for the other curves here.
    """
    if x not in ("step", "update"):
        raise ValueError(
            f"x={x!r} is not aligned across seeds; valid choices are ['step', 'update'] "
            "(for episodes use grid_curves)"
        )
    groups = {}
    for r in rows:
        key = cell_key(r, swept)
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


def eval_curves(rows, y="eval_return", swept=()):
    """``{(env, penalty, kernel): (steps, [S, len(steps)])}`` of the deterministic evaluations.

    The steps are those at which some seed of the cell was evaluated; a seed not evaluated
    at a step has NaN there. Nothing is carried forward or smoothed: each point is a
    number a table could report. Cells with no evaluation are left out.
    """
    groups = {}
    for r in rows:
        if r.get(y) in (None, ""):
            continue
        key = cell_key(r, swept)
        groups.setdefault(key, {}).setdefault(int(r["seed"]), []).append(
            (float(r["step"]), float(r[y]))
        )
    curves = {}
    for key, by_seed in groups.items():
        xs = sorted({p[0] for pts in by_seed.values() for p in pts})
        index = {v: i for i, v in enumerate(xs)}
        mat = np.full((len(by_seed), len(xs)), np.nan)
        for s, seed in enumerate(sorted(by_seed)):
            for px, py in by_seed[seed]:
                mat[s, index[px]] = py
        curves[key] = (np.asarray(xs), mat)
    return curves


def band(mat):
    """``(mean, low, high)`` per column of ``[S, X]``: the t 95% band of the mean, clipped to
    the min and max of the column's finite values (NaN where a column has none)."""
    mat = np.asarray(mat, float)
    stats = [mean_ci95(mat[:, i]) for i in range(mat.shape[1])]
    mean = np.array([m for m, _ in stats])
    half = np.nan_to_num(np.array([h for _, h in stats]))
    fin = np.isfinite(mat)
    with np.errstate(invalid="ignore"):
        lo = np.where(fin.any(0), np.nanmin(np.where(fin, mat, np.inf), axis=0), np.nan)
        hi = np.where(fin.any(0), np.nanmax(np.where(fin, mat, -np.inf), axis=0), np.nan)
    return mean, np.clip(mean - half, lo, hi), np.clip(mean + half, lo, hi)


def plot_curves(
    rows, path, x="step", y="episode_return", title=None, smooth=5, with_eval=True, swept=()
):
    """Saves a figure with one panel per env (Fig. 5 layout for the paper's four tasks).

    With ``with_eval`` (and ``x == "step"``), each env's deterministic evaluation return
    (:func:`eval_curves`) is drawn beside its training return ``y``. ``swept``: the grid's
    fields (a curve per point).
    """
    evals = eval_curves(rows, swept=swept) if with_eval and x == "step" else None
    curves = seed_curves(rows, x, y, smooth, swept=swept)
    return draw_curves(curves, path, x=x, y=y, title=title, eval_curves=evals)


#: Colours of the cells whose penalty column is none of COLORS' (e.g. a comparison's
#: entries ``cim_paper``, ``cim_authors``), in the order they come in a panel.
EXTRA_COLORS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def _label(pen, kern):
    from cimppo_jax.penalties.labels import labels  # the run labels' table

    label = labels().get(pen)
    if label is not None and label.title:  # e.g. a CIM variant's runs
        return f"{label.title} ({kern})"
    if pen not in COLORS:  # a name the table does not hold, as it is
        return pen
    return f"{pen.upper()}-PPO" + (f" ({kern})" if label is not None and label.per_kernel else "")


def _draw_panel(ax, curves, env, markers, keys=None):
    # One panel: per cell the mean, and a clipped band or (few seeds) each seed's line.
    # The points of a grid get colours of their own, in the order they come in ``keys``
    # (every panel's cells, so that a cell has one colour in all of a figure's panels).
    keys = list(curves) if keys is None else keys
    points = list(dict.fromkeys(key_point(k) for k in keys if k[0] == env and key_point(k)))
    others = list(dict.fromkeys(k[1] for k in keys if k[0] == env and k[1] not in COLORS))
    for key, (xs, mat) in curves.items():
        (e, pen, kern), point = key[:3], key_point(key)
        if e != env:
            continue
        if point:
            color = f"C{points.index(point) % 10}"
        else:
            color = COLORS.get(pen) or EXTRA_COLORS[others.index(pen) % len(EXTRA_COLORS)]
        label = _label(pen, kern) + (f" [{point_label(point)}]" if point else "")
        marker = "o" if markers or len(xs) == 1 else None
        every = np.isfinite(mat).all(axis=0)  # the mean where every seed has a value
        mean, lo, hi = band(mat)
        n = mat.shape[0]
        ax.plot(
            xs[every],
            mean[every],
            label=f"{label}, {n} seeds",
            color=color,
            marker=marker,
            ms=3,
        )
        if n < MIN_BAND_SEEDS:
            for row in mat:
                ok = np.isfinite(row)
                ax.plot(xs[ok], row[ok], color=color, alpha=0.35, lw=0.8, marker=marker, ms=2)
        else:
            ax.fill_between(xs[every], lo[every], hi[every], alpha=0.2, color=color)


def draw_curves(curves, path, x="step", y="episode_return", title=None, eval_curves=None):
    """Draws ``{(env, penalty, kernel): (xs, [S, len(xs)])}`` curves: mean and 95% band.

    One panel per env (2 x 2 for the paper's four tasks, Fig. 5), one curve per penalty.
    ``curves`` comes from :func:`seed_curves` or :func:`grid_curves`. With ``eval_curves``
    (:func:`eval_curves`, non-empty), each env gets two panels side by side: the
    deterministic evaluation return, then ``curves``. Bands are clipped to the seeds'
    range; below :data:`MIN_BAND_SEEDS` seeds each seed is drawn instead of a band.
    """
    fig = curves_figure(curves, x=x, y=y, title=title, eval_curves=eval_curves)
    fig.savefig(path, dpi=110)
    return path


def curves_figure(curves, x="step", y="episode_return", title=None, eval_curves=None):
    """The :class:`~matplotlib.figure.Figure` :func:`draw_curves` saves."""
    evals = eval_curves or {}
    envs = list(dict.fromkeys([k[0] for k in evals] + [k[0] for k in curves]))
    if evals:
        cols, nrows = 2, max(1, len(envs))
        panels = [(env, which) for env in envs for which in ("eval", "train")]
    else:
        cols = max(1, min(len(envs), 2 if len(envs) == 4 else 3))
        nrows = max(1, math.ceil(len(envs) / cols))
        panels = [(env, "train") for env in envs]
    # A bare Figure (no pyplot): works headless and leaves a notebook's backend alone.
    fig = Figure(figsize=(5.5 * cols, 4 * nrows))
    axes = fig.subplots(nrows, cols, squeeze=False)
    if not envs:
        axes[0, 0].text(0.5, 0.5, "no episode has ended yet", ha="center", va="center")
        axes[0, 0].set_axis_off()
    keys = list(dict.fromkeys([*curves, *evals]))
    for ax, (env, which) in zip(axes.flat, panels, strict=False):
        if which == "eval":
            _draw_panel(ax, evals, env, markers=True, keys=keys)
            ax.set_title(f"{env}: deterministic evaluation")
            ax.set_ylabel("eval return (mean action)")
            ax.set_xlabel("environment steps")
        else:
            _draw_panel(ax, curves, env, markers=False, keys=keys)
            ax.set_title(f"{env}: training" if evals else env)
            ax.set_xlabel({"step": "environment steps", "episodes": "episodes"}.get(x, x))
            ax.set_ylabel(y.replace("_", " "))
        if x == "step":
            ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    for ax in list(axes.flat)[max(1, len(panels)) :]:
        ax.set_visible(False)
    fig.suptitle(
        title
        or "mean over seeds (counts in the legend); band: 95% CI of the mean clipped to the "
        f"seeds' range; each seed drawn below {MIN_BAND_SEEDS} seeds"
    )
    fig.tight_layout()
    return fig


# Per-update rows of a host-stepped run often hold no finished episode (one env, 32 steps
# per update in the paper preset), so each seed's curve is interpolated onto a common grid
# before the mean and band are taken.


def _float(v):
    return float(v) if v not in (None, "") else float("nan")


def grid_curves(rows, x="step", y="episode_return", points=200, window=0.02, swept=()):
    """``{(env, penalty, kernel): (grid, [S, points])}``: per-seed curves on a common grid.

    Each seed's points with a finite ``y`` are smoothed by a moving average over
    ``window`` of the x-range, then interpolated onto ``points`` x values up to the
    smallest final x over seeds (so that every grid point has every seed).
    """
    groups = {}
    for r in rows:
        key = cell_key(r, swept)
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


def plot_grid_curves(
    rows, path, x="step", y="episode_return", title=None, with_eval=False, swept=()
):
    """Like :func:`plot_curves`, but each seed's curve is interpolated onto a common grid
    first (:func:`grid_curves`), so ``x`` may be ``episodes``, which differ per seed. With
    ``with_eval`` (and ``x == "step"``) the deterministic evaluations are drawn beside."""
    evals = eval_curves(rows, swept=swept) if with_eval and x == "step" else None
    curves = grid_curves(rows, x, y, swept=swept)
    return draw_curves(curves, path, x=x, y=y, title=title, eval_curves=evals)


def episode_plots(rows, out_dir, envs, swept=()):
    """``curves_episodes.png`` (return against episodes, Fig. 5's x-axis) for ``envs``.

    ``envs`` are the host-stepped (Gymnasium) tasks of the rows. When every row is one of
    them, ``curves.png`` (against steps) is redrawn with the interpolated curves, which
    have no gaps where updates saw no episode end, beside the deterministic evaluations.
    Returns the paths written. ``swept``: the grid's fields (a curve per point).
    """
    envs = set(envs)
    mine = [r for r in rows if r["env"] in envs]
    if not mine or not any(r.get("episodes") not in (None, "") for r in mine):
        return []
    episodes = os.path.join(out_dir, "curves_episodes.png")
    paths = [plot_grid_curves(mine, episodes, x="episodes", swept=swept)]
    if len(mine) == len(rows):
        curves = os.path.join(out_dir, "curves.png")
        paths.append(plot_grid_curves(mine, curves, x="step", with_eval=True, swept=swept))
    return paths


def sensitivity_figure(lines, limits=None, title=None, xlabel="coefficient (log scale)"):
    """The :class:`~matplotlib.figure.Figure` :func:`sensitivity_plot` saves."""
    fig = Figure(figsize=(7, 4.5))
    ax = fig.subplots()
    lo_lim, hi_lim = (-math.inf, math.inf) if limits is None else limits
    for label, (xs, mat) in lines.items():
        xs, mat = np.asarray(xs, float), np.atleast_2d(np.asarray(mat, float))
        order = np.argsort(xs)
        xs, mat = xs[order], mat[:, order]
        mean, lo, hi = band(mat)
        lo, hi = np.clip(lo, lo_lim, hi_lim), np.clip(hi, lo_lim, hi_lim)
        ok = np.isfinite(mean)
        n = int(np.isfinite(mat).any(axis=1).sum())
        (line,) = ax.plot(xs[ok], mean[ok], marker="o", ms=4, label=f"{label}, {n} seeds")
        if n >= 2:
            ax.fill_between(xs[ok], lo[ok], hi[ok], color=line.get_color(), alpha=0.2)
        if n < MIN_BAND_SEEDS:  # the band says little: each seed's return as a dot too
            for row in mat:
                fin = np.isfinite(row)
                ax.plot(xs[fin], row[fin], color=line.get_color(), alpha=0.5, ls="", marker=".")
    ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("final eval return (mean action)")
    ax.grid(alpha=0.3, which="both")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    ax.set_title(title or "final return against the coefficient", fontsize=10)
    fig.tight_layout()
    return fig


def sensitivity_plot(lines, path, limits=None, title=None, xlabel="coefficient (log scale)"):
    """Saves the final return against each line's coefficient: the sensitivity figure.

    ``lines``: ``{label: (coefficients [P], finals [S, P])}``, one line per entry (each
    with its own coefficient, all on one log x-axis). The mean over seeds at each point,
    with the t 95% band of :func:`band` (clipped to the seeds' range), clipped again to
    ``limits`` (the ``(low, high)`` returns the task can have, if known). A grid stage has
    few seeds (3): below :data:`MIN_BAND_SEEDS` each seed's return is also drawn, as a dot.
    """
    sensitivity_figure(lines, limits=limits, title=title, xlabel=xlabel).savefig(path, dpi=110)
    return path
