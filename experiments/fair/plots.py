"""The report's plots: each entry's sensitivity to its coefficient, and the curves."""

from __future__ import annotations

import os

import numpy as np

from cimppo_jax import tasks
from cimppo_jax.analysis.plots import plot_curves, sensitivity_plot
from experiments.fair.markdown import _safe
from experiments.fair.rows import point_of, stage_rows

#: The returns a task can have, where known: the sensitivity bands are clipped to them.
RETURN_RANGE = tasks.column("return_range")


def _sensitivity_lines(entries: dict) -> dict:
    """``{label: (values, finals [seeds, points])}`` of :func:`sensitivity_plot`, from
    ``{entry: {"field", "points"}}``. A diverged point has no final return: a gap in its
    line, named in the label."""
    lines = {}
    for n, g in entries.items():
        seeds = sorted({s for p in g["points"] for s in p["final"]})
        if seeds:
            mat = np.array([[p["final"].get(s, np.nan) for p in g["points"]] for s in seeds])
            lost = [f"{p['value']:g}" for p in g["points"] if p.get("diverged")]
            label = f"{n} ({g['field']}" + (f"; diverged at {', '.join(lost)})" if lost else ")")
            lines[label] = ([p["value"] for p in g["points"]], mat)
    return lines


def write_plots(out, report) -> None:
    """``plots/`` of ``out``: the sensitivity of the grid and of each transfer, the curves of
    the fresh seeds and of each transfer's first points."""
    plots = os.path.join(out, "plots")
    os.makedirs(plots, exist_ok=True)
    lines = _sensitivity_lines(report["grid"])
    if lines:
        sensitivity_plot(
            lines,
            os.path.join(plots, "sensitivity.png"),
            limits=RETURN_RANGE.get(report["task"]),
            title=f"{report['task']}: final deterministic evaluation return against each "
            "entry's coefficient",
        )
    fresh_rows = [
        r
        for n, f in report["fresh"].items()
        for r in stage_rows(os.path.join(out, "fresh", n), f["field"], [f["value"]])
    ]
    if fresh_rows:
        plot_curves(fresh_rows, os.path.join(plots, "fresh_curves.png"))
    for source, entries in report["transfer"].items():
        name = _safe(source)
        lines = _sensitivity_lines(entries)
        if lines:
            sensitivity_plot(
                lines,
                os.path.join(plots, f"transfer_{name}.png"),
                limits=RETURN_RANGE.get(report["task"]),
                title=f"{report['task']}: final return at {source}'s transferred points",
            )
        rows = []
        for n, t in entries.items():
            values = [p["value"] for p in t["points"]]
            run_dir = os.path.join(out, "transfer", source, n)
            rows += [
                r
                for r in stage_rows(run_dir, t["field"], values)
                if point_of(r, t["field"], values) == 0
            ]
        if rows:
            plot_curves(rows, os.path.join(plots, f"transfer_{name}_curves.png"))
