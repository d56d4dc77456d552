"""The report's numbers (:func:`build_report`), from ``--out``'s files only, and the files
it writes (:func:`write_report`)."""

from __future__ import annotations

import os

import numpy as np

from cimppo_jax import analysis
from cimppo_jax.analysis.aggregate import TASK_BOUNDS
from cimppo_jax.analysis.stats import ALPHA, TIE_TOLERANCE, difference, holm_decisions
from cimppo_jax.tasks import column
from experiments.fair.falls import fall_rates
from experiments.fair.markdown import report_markdown
from experiments.fair.plots import write_plots
from experiments.fair.record import entry_run, normalise, run_record, swept
from experiments.fair.rows import _f, diverged_points, is_split, runs_of, stage_rows
from experiments.fair.score import point_stats
from experiments.fair.verdicts import _first_points, verdict


def _num_updates(record, name) -> int:
    return int(entry_run(record, name).config.num_updates)


def run_rate(programs, field) -> dict:
    """The measured speed of ``programs`` (each one program's rows, on its own clock):
    ``env_steps_per_s`` (all their env steps over their wall time, compilation included)
    and ``median_chunk_sps`` (per compiled chunk)."""
    steps = seconds = 0.0
    sps = []
    for rows in programs:
        last, wall = {}, 0.0
        for r in rows:
            key = (r.get(field), r["seed"])
            last[key] = max(last.get(key, 0.0), _f(r["step"]))
            wall = max(wall, _f(r["wall_time"]))
        steps, seconds = steps + float(sum(last.values())), seconds + wall
        sps += [_f(r.get("sps")) for r in rows]
    if not sps:
        return {"env_steps": 0, "wall_s": float("nan"), "env_steps_per_s": float("nan")}
    sps = np.array(sps)
    return {
        "env_steps": int(steps),
        "wall_s": seconds,
        "env_steps_per_s": steps / seconds if seconds > 0 else float("nan"),
        "median_chunk_sps": float(np.nanmedian(sps)) if np.isfinite(sps).any() else float("nan"),
    }


def stage_rate(run_dir, field, values) -> dict:
    """:func:`run_rate` of ``run_dir``: its program and, once split, its points' runs (the
    steps the program took before it stopped were spent too)."""
    programs = [analysis.read_rows(d) for d, _ in runs_of(run_dir, field, values)]
    if is_split(run_dir):
        programs.append(analysis.read_rows(run_dir))
    return run_rate(programs, field)


def _stage_points(run_dir, field, values, seeds, num_updates) -> list[dict]:
    return point_stats(
        stage_rows(run_dir, field, values),
        field,
        values,
        seeds,
        num_updates,
        diverged_points(run_dir, field, values),
    )


#: ``{task: margin}`` of the equivalence tests (:data:`cimppo_jax.tasks.TASKS`).
MARGINS = column("equivalence_margin")
#: ``{task: return}`` below which a run fell (:mod:`experiments.fair.falls`).
FALL_LINES = column("fall_below")


def versus_clip(points: dict, task_max, tol, names, margin=None) -> tuple[dict, dict]:
    """``({"<n>-clip": difference}, {...})`` of the final returns and of the AUCs of each
    entry ``n`` of ``names`` against clip, paired by seed (:func:`difference`, with its raw
    ``p`` and, given ``margin``, its equivalence test); ``points``: ``{entry: point}``
    (:func:`point_stats`), only complete points compared. A tie at ``task_max`` decides
    nothing for the final returns; the AUC has no maximum to tie at. The Holm decisions
    come after, over the whole report (:func:`decide`)."""
    final, auc = {}, {}
    clip = points.get("clip")
    if clip is None or not clip["complete"]:
        return final, auc
    for n in names:
        if n not in points or not points[n]["complete"]:
            continue
        for out, key, top in ((final, "final", task_max), (auc, "auc", None)):
            d = difference(
                points[n][key], clip[key], task_max=top, tie_tol=tol, margin=margin, with_p=True
            )
            d["direction"] = {"a > b": f"{n} > clip", "b > a": f"clip > {n}", None: None}[
                d["direction"]
            ]
            out[f"{n}-clip"] = d
    return final, auc


def _add_rate(report, name, run_dir, field, values) -> None:
    # A stage that has not run has no rows and no speed (and no row in the table).
    rate = stage_rate(run_dir, field, values)
    if rate["env_steps"]:
        report["rates"][name] = rate


def build_report(out) -> dict:
    """The report's numbers, from the files in ``out`` (``config.json``, rows, picks)."""
    record = analysis.load_record(out)
    try:
        record = normalise(record, os.path.join(out, "config.json"))
    except ValueError:
        what = "a sweep's directory" if "cells" in record else "another kind of directory"
        raise ValueError(
            f"{out!r} is not a fair comparison's directory (its config.json has no "
            f"'runs': {what}); give the --out of an experiments.fair_comparison run"
        ) from None
    task = record["task"]
    grids = {n: swept(record, n) for n in record["entries"]}  # (field, values)
    report = {
        "task": task,
        "grid_seeds": record["grid_seeds"],
        "fresh_seeds": record["fresh_seeds"],
        "total_steps": {
            n: run_record(record, n)["config"]["total_steps"] for n in record["entries"]
        },
        "grid": {},
        "picks": None,
        "fresh": {},
        "differences": {},
        "auc_differences": {},
        "transfer": {},
        "transfer_differences": {},
        "rates": {},
    }
    for n in record["entries"]:
        run_dir, (field, values) = os.path.join(out, "grid", n), grids[n]
        _add_rate(report, f"grid/{n}", run_dir, field, values)
        report["grid"][n] = {
            "field": field,
            "points": _stage_points(
                run_dir, field, values, record["grid_seeds"], _num_updates(record, n)
            ),
        }
    picks_path = os.path.join(out, "picks.json")
    if os.path.exists(picks_path):
        picks = analysis.load_json(picks_path)
        report["picks"] = {n: d["best"] for n, d in picks["entries"].items()}
        for n, best in report["picks"].items():
            run_dir, field = os.path.join(out, "fresh", n), grids[n][0]
            _add_rate(report, f"fresh/{n}", run_dir, field, [best])
            (p,) = _stage_points(
                run_dir, field, [best], record["fresh_seeds"], _num_updates(record, n)
            )
            if p["final"] or p["diverged"]:
                report["fresh"][n] = {"field": field, **p}
    tpath = os.path.join(out, "transfer_picks.json")
    if os.path.exists(tpath):
        for source, t in analysis.load_json(tpath).items():
            report["transfer"][source] = {}
            for n, values in t["entries"].items():
                run_dir, field = os.path.join(out, "transfer", source, n), grids[n][0]
                _add_rate(report, f"transfer/{source}/{n}", run_dir, field, values)
                report["transfer"][source][n] = {
                    "field": field,
                    "points": _stage_points(
                        run_dir, field, values, record["fresh_seeds"], _num_updates(record, n)
                    ),
                }
    return decide(report)


#: The order of a report's keys (:func:`build_report`, :func:`decide`).
KEYS = (
    "task",
    "grid_seeds",
    "fresh_seeds",
    "total_steps",
    "grid",
    "picks",
    "fresh",
    "differences",
    "auc_differences",
    "transfer",
    "transfer_differences",
    "falls",
    "rates",
    "family",
    "verdict",
)


def decide(report) -> dict:
    """The comparisons of ``report`` from its points, their Holm decisions, its verdict.

    Fills ``differences`` and ``auc_differences`` (the fresh stage's entries against clip),
    ``transfer_differences`` (each transfer's first points against clip's), ``falls``
    (where the task has a fall line: the fall rates of the same points), ``family``
    (what was adjusted together) and ``verdict``, and returns it with its keys in the order
    of :data:`KEYS`; reads only the ``fresh`` and
    ``transfer`` points, so a committed ``report.json`` decides again (:func:`regenerate`).
    The family: every test of the report, each comparison's difference test and its
    equivalence test at the task's margin (:data:`MARGINS`), Holm at :data:`ALPHA`.
    """
    task = report["task"]
    bounds, margin = TASK_BOUNDS.get(task), MARGINS.get(task)
    task_max, tol = (
        (None, 0.0) if bounds is None else (bounds[1], TIE_TOLERANCE * abs(bounds[1] - bounds[0]))
    )
    names = [n for n in report["fresh"] if n != "clip"]
    report["differences"], report["auc_differences"] = versus_clip(
        report["fresh"], task_max, tol, names, margin
    )
    tests = [*report["differences"].values(), *report["auc_differences"].values()]
    report["transfer_differences"] = {}
    for source, entries in report["transfer"].items():
        first = _first_points(entries)
        final, auc = versus_clip(first, task_max, tol, [n for n in first if n != "clip"], margin)
        report["transfer_differences"][source] = {"final": final, "auc": auc}
        tests += [*final.values(), *auc.values()]
    # The fall rates (a secondary family of their own), where the task has a fall line.
    below = FALL_LINES.get(task)
    falls = {"fresh": fall_rates(report["fresh"], below, names)}
    for source, entries in report["transfer"].items():
        first = _first_points(entries)
        falls[source] = fall_rates(first, below, [n for n in first if n != "clip"])
    report.pop("falls", None)
    if any(falls.values()):
        report["falls"] = {k: v for k, v in falls.items() if v}
    report.pop("verdict", None)
    report["family"] = {
        "method": "Holm",
        "alpha": ALPHA,
        "tests": holm_decisions(tests, ALPHA),
        "comparisons": len(tests),
        "equivalence_margin": margin,
    }
    report["verdict"] = verdict(report)
    order = [k for k in KEYS if k in report]
    return {**{k: report[k] for k in order}, **{k: v for k, v in report.items() if k not in KEYS}}


def _write(out, report) -> None:
    analysis.write_json(os.path.join(out, "report.json"), report)
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write(report_markdown(report))


def write_report(out) -> dict:
    """``report.json``, ``report.md`` and ``plots/`` of ``out``, from its files only."""
    report = build_report(out)
    write_plots(out, report)
    _write(out, report)
    return report


def regenerate(out) -> dict:
    """``report.json`` and ``report.md`` of ``out`` decided again from its own
    ``report.json`` (:func:`decide`: the points are kept, the comparisons, the family and
    the verdict recomputed): the committed reports, whose runs are not in the repository,
    follow the report code this way. The plots are left as they are."""
    report = decide(analysis.load_json(os.path.join(out, "report.json")))
    _write(out, report)
    return report
