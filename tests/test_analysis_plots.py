"""Curves a reader can trust (:mod:`cimppo_jax.analysis.plots`): the evaluation return beside
the training return, bands inside the seeds' range, each seed drawn when there are few."""

import numpy as np
from matplotlib.collections import PolyCollection

from cimppo_jax.analysis import plots


def _rows(seeds, updates=6, eval_every=2, env="inverted_pendulum", pen="clip"):
    rows = []
    for s in range(seeds):
        for u in range(1, updates + 1):
            ev = min(1000.0, 400.0 * u) if s else 1000.0  # seed 0 at the max from the start
            rows.append(
                {
                    "env": env,
                    "penalty": pen,
                    "kernel": "gaussian",
                    "seed": str(s),
                    "update": str(u),
                    "step": str(100 * u),
                    "episode_return": str(50.0 * u + s),
                    "eval_return": str(ev) if u % eval_every == 0 else "",
                }
            )
    return rows


def test_eval_curves_are_the_evaluations_themselves():
    rows = _rows(2) + [
        {**_rows(3)[-1], "seed": "2", "update": "7", "step": "700", "eval_return": "5.0"}
    ]
    ((xs, mat),) = plots.eval_curves(rows).values()
    assert xs.tolist() == [200.0, 400.0, 600.0, 700.0]
    assert mat[0].tolist()[:3] == [1000.0, 1000.0, 1000.0] and np.isnan(mat[0, 3])
    assert mat[1].tolist()[:3] == [800.0, 1000.0, 1000.0]
    # Seed 2 was evaluated once, at 700: NaN elsewhere, nothing carried forward.
    assert np.isnan(mat[2, :3]).all() and mat[2, 3] == 5.0


def test_bands_stay_within_the_seeds_range():
    mat = np.array([[1000.0, 0.0, 3.0], [1000.0, 900.0, 3.0], [940.0, 950.0, np.nan]])
    mean, lo, hi = plots.band(mat)
    assert mean[0] == 980.0 and hi[0] == 1000.0  # the t band reaches 1066: no seed did
    assert lo[0] == 940.0
    assert lo[1] == 0.0 and hi[1] == 950.0
    assert lo[2] == hi[2] == 3.0  # a column with zero spread
    assert np.all(lo <= mean) and np.all(mean <= hi)


def _panel(fig, title):
    return next(ax for ax in fig.axes if ax.get_title() == title)


def test_evaluation_beside_training_and_seeds_drawn_below_five(tmp_path):
    rows = _rows(3)
    fig = plots.curves_figure(plots.seed_curves(rows), eval_curves=plots.eval_curves(rows))
    ev = _panel(fig, "inverted_pendulum: deterministic evaluation")
    tr = _panel(fig, "inverted_pendulum: training")
    for ax in (ev, tr):  # 3 seeds: the mean and a thin line per seed, no band
        assert len(ax.lines) == 1 + 3
        assert not any(isinstance(c, PolyCollection) for c in ax.collections)
    assert ev.lines[0].get_ydata().max() <= 1000.0  # the eval mean, at most the max
    assert ev.lines[0].get_xdata().tolist() == [200.0, 400.0, 600.0]
    assert plots.plot_curves(rows, str(tmp_path / "c.png")) == str(tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 0


def test_five_seeds_get_a_clipped_band():
    rows = _rows(5)
    fig = plots.curves_figure(plots.seed_curves(rows), eval_curves=plots.eval_curves(rows))
    ev = _panel(fig, "inverted_pendulum: deterministic evaluation")
    (poly,) = [c for c in ev.collections if isinstance(c, PolyCollection)]
    assert len(ev.lines) == 1
    assert poly.get_paths()[0].vertices[:, 1].max() <= 1000.0  # t band clipped at the max
    # Without eval curves, the old layout: one panel per env, titled by the env.
    fig = plots.curves_figure(plots.seed_curves(rows))
    assert [ax.get_title() for ax in fig.axes if ax.get_visible()] == ["inverted_pendulum"]


def test_sensitivity_plot_draws_each_entry_on_a_log_axis_with_clipped_bands(tmp_path):
    rng = np.random.default_rng(0)
    five = np.clip(900 + 100 * rng.normal(size=(5, 3)), 0, 1000)
    five[:, 2] = 1000.0  # every seed at the max: the band must not pass it
    lines = {
        "clip (epsilon)": ([0.3, 0.1, 0.2], five),  # unsorted coefficients are sorted
        "kl (d_targ)": ([0.01, 0.1, 0.3], np.full((3, 3), 500.0)),  # 3 seeds: lines
    }
    fig = plots.sensitivity_figure(lines, limits=(0.0, 1000.0))
    (ax,) = fig.axes
    assert ax.get_xscale() == "log"
    assert ax.lines[0].get_xdata().tolist() == [0.1, 0.2, 0.3]
    assert len(ax.lines) == 1 + 1 + 3  # clip's mean; kl's mean and dots per seed
    clip_band, kl_band = [c for c in ax.collections if isinstance(c, PolyCollection)]
    ys = clip_band.get_paths()[0].vertices[:, 1]
    assert ys.max() <= 1000.0 and ys.min() >= five.min()
    assert set(kl_band.get_paths()[0].vertices[:, 1]) == {500.0}  # zero spread: zero width
    labels = ax.get_legend_handles_labels()[1]
    assert labels == ["clip (epsilon), 5 seeds", "kl (d_targ), 3 seeds"]
    path = str(tmp_path / "s.png")
    assert plots.sensitivity_plot(lines, path) == path and (tmp_path / "s.png").stat().st_size


def test_entries_of_other_names_get_colours_and_labels_of_their_own():
    # A comparison's entries (cim_paper, cim_authors) beside the known penalties: every
    # curve a colour of its own, labelled by its name (a CIM variant as one, with its kernel).
    rows = [r for pen in ("clip", "kl", "cim_paper", "cim_authors") for r in _rows(5, pen=pen)]
    fig = plots.curves_figure(plots.seed_curves(rows))
    lines = {line.get_label(): line.get_color() for line in _panel(fig, "inverted_pendulum").lines}
    assert list(lines) == [
        "CLIP-PPO, 5 seeds",
        "KL-PPO, 5 seeds",
        "CIM-PPO, paper variant (gaussian), 5 seeds",
        "CIM-PPO, authors variant (gaussian), 5 seeds",
    ]
    assert len(set(lines.values())) == 4
    # An entry not evaluated yet (cim_paper) leaves the others' colours the same in the
    # evaluation panel as in the training one.
    evals = {k: v for k, v in plots.seed_curves(rows).items() if k[1] != "cim_paper"}
    fig = plots.curves_figure(plots.seed_curves(rows), eval_curves=evals)
    ev, train = fig.axes[0], fig.axes[1]
    colour = {ax: {ln.get_label(): ln.get_color() for ln in ax.lines} for ax in (ev, train)}
    assert colour[ev] == {k: v for k, v in colour[train].items() if "paper" not in k}
