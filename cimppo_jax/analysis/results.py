"""Results of a run directory: ``metrics.csv`` rows, final returns, comparisons, summary.

A run directory (what :func:`cimppo_jax.brax.runner.run_brax` and
:func:`cimppo_jax.gym.runner.run_gym` write to) holds one ``metrics.csv`` row per seed per
update, identified by ``env``, ``penalty``, ``kernel`` and ``seed``. Here it becomes:

- per cell ``(env, penalty, kernel)``, the per-seed final returns (:func:`final_returns`);
- per task, the comparison of its penalties at the budget all of them were evaluated at
  (:func:`common_eval_step`, :func:`cimppo_jax.analysis.stats.compare_penalties`);
- ``summary.json`` (strict JSON: ``null`` where a number is missing), ``claim.json`` (the
  penalties across tasks, :func:`cimppo_jax.analysis.aggregate.aggregate_claim`) and the
  curves (:func:`summarize`);
- one directory merged from several that differ in one setting only (:func:`merge_runs`).

A *cell* is ``(kind, env, penalty, kernel)`` with kind ``"brax"`` or ``"gym"``; the kind
only decides which tasks also get a plot against episodes.

A run of a hyper-parameter grid (``run_brax``/``run_gym(..., grid=...)``) holds several
points, told apart by the columns of its swept fields: with ``swept`` naming them, every
point is a group of its own (key ``(env, penalty, kernel, point)``, see
:mod:`cimppo_jax.analysis.grouping`): its own final returns, summary entry (with
``grid_point``), table row and curve, and the penalties of a task are compared point by
point (task ``"env [alpha=0.1]"``). :func:`summarize` reads ``swept`` from a sweep's
``config.json`` unless given.
"""

from __future__ import annotations

import csv
import json
import math
import os

import numpy as np

from cimppo_jax.analysis import stats
from cimppo_jax.analysis.aggregate import TASK_BOUNDS, aggregate_claim
from cimppo_jax.analysis.grouping import cell_key, key_point, point_label, point_of, task_name
from cimppo_jax.analysis.plots import episode_plots, plot_curves
from cimppo_jax.runs.loggers import read_rows as runs_read_rows
from cimppo_jax.tasks import column
from cimppo_jax.trainers import get_trainer

#: Each task's equivalence margin (``TaskInfo.equivalence_margin``).
MARGINS = column("equivalence_margin")

#: The penalties in the paper's order of its claim (CIM >= Clip > KL), for sorting.
PENALTY_ORDER = ("clip", "kl", "cim")

#: Each task's return range (``TaskInfo.return_range``): no table interval is wider.
RETURN_RANGES = column("return_range")

#: Fewer seeds than this: the table shows the per-seed values, not a t interval (over 2
#: seeds the 95% t interval is +-12.7 standard errors: on inverted_pendulum, seeds of 1000
#: and -50 gave "475 +- 6671" on a return bounded by 0..1000).
MIN_SEEDS_FOR_INTERVAL = 3

#: What the table shows beside a mean (``final_return_display`` in ``summary.json``).
T_INTERVAL, PER_SEED, MIN_MAX = "t interval", "per-seed values", "min/max"


def read_rows(out_dir) -> list[dict]:
    """The rows of ``out_dir/metrics.csv`` as dicts of strings (``[]`` if there is none),
    read by the logger's own reader (:func:`cimppo_jax.runs.loggers.read_rows`): a line
    torn by a run that is writing is dropped."""
    return runs_read_rows(os.path.join(os.fspath(out_dir), "metrics.csv"))


def _finite(values):
    v = np.asarray([np.nan if x is None else x for x in values], float)
    return v[np.isfinite(v)]


def _f(v):
    return float(v) if v not in (None, "") else float("nan")


def final_returns(rows, last_fraction=0.1, swept=()):
    """Per (env, penalty, kernel): per-seed final returns and the step they were taken at.

    The final return of a seed is its last deterministic evaluation (``eval_step`` is
    the latest step one was taken at, ``steps`` the last step logged); the final training
    return is the mean episode return over the last ``last_fraction`` of its updates.
    ``swept``: the fields of a grid; each point is then keyed ``(env, penalty, kernel,
    point)``.
    """
    by_cell = {}
    for r in rows:
        key = cell_key(r, swept)
        by_cell.setdefault(key, {}).setdefault(int(r["seed"]), []).append(r)
    out = {}
    for key, seeds in by_cell.items():
        evals, trains, steps, eval_steps = [], [], [], []
        for seed in sorted(seeds):
            rs = sorted(seeds[seed], key=lambda r: int(r["update"]))
            ev = [r for r in rs if r.get("eval_return") not in (None, "")]
            evals.append(_f(ev[-1]["eval_return"]) if ev else float("nan"))
            eval_steps.append(int(_f(ev[-1]["step"])) if ev else 0)
            tail = rs[-max(1, int(len(rs) * last_fraction)) :]
            vals = np.array([_f(r["episode_return"]) for r in tail])
            trains.append(float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan"))
            steps.append(int(_f(rs[-1]["step"])))
        out[key] = {
            "seeds": sorted(seeds),
            "eval": evals,
            "train": trains,
            "steps": max(steps),
            "eval_step": max(eval_steps),
        }
    return out


def common_eval_step(rows, swept=()) -> int | None:
    """The largest step at which every (cell, seed) in ``rows`` has been evaluated.

    ``None`` when some seed has no evaluation. Cells of one sweep share the evaluation
    schedule, so a comparison capped at this step compares every penalty at the same
    budget, also when a sweep was stopped part-way (later penalties shorter).
    """
    last = {}
    for r in rows:
        if r.get("eval_return") not in (None, ""):
            key = (*cell_key(r, swept), r["seed"])
            last[key] = max(last.get(key, 0), int(_f(r["step"])))
    seeds = {(*cell_key(r, swept), r["seed"]) for r in rows}
    if not seeds or seeds - last.keys():
        return None
    return min(last.values())


def strict_json(obj):
    """``obj`` with every non-finite float replaced by ``None`` (tuples become lists).

    What ``json.dump(..., allow_nan=False)`` accepts: NaN is not JSON.
    """
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path, obj) -> None:
    """Writes ``obj`` as strict JSON (NaN as ``null``), atomically (a temp file, renamed)."""
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump(strict_json(obj), f, indent=2, allow_nan=False)
    os.replace(tmp, path)


def _keys_of(finals, env, pen, kern):
    # The groups of one cell: itself, or each of its grid points in the order they came.
    return [k for k in finals if k[:3] == (env, pen, kern)]


def compare_tasks(rows, cells, bounds=None, swept=()) -> dict:
    """``{env: comparison}`` of the penalties of every task with two or more evaluated.

    The comparison (:func:`cimppo_jax.analysis.stats.compare_penalties`, plus ``step`` and
    ``sentence``) is taken at the largest step every compared cell was evaluated at
    (:func:`common_eval_step`), and its sentence says so when that is short of a cell's
    own. Every pair of every task is one family, Holm-adjusted together
    (:func:`cimppo_jax.analysis.stats.holm_comparisons`); a task with an equivalence
    margin (:mod:`cimppo_jax.tasks`) has its pairs tested for equivalence too. A cell not
    evaluated yet has nothing to compare and is left out. Penalties that ran the same seeds
    are compared seed by seed (paired); a tie at the task's maximum
    (``bounds`` or :data:`cimppo_jax.analysis.aggregate.TASK_BOUNDS`) decides nothing.
    With ``swept`` (a grid's fields), each point of a task is a task of its own, named
    ``"env [alpha=0.1]"`` (:func:`cimppo_jax.analysis.grouping.task_name`).
    """
    table = TASK_BOUNDS if bounds is None else bounds
    finals = final_returns(rows, swept=swept)
    by_task = {}
    for _, env, pen, kern in cells:
        for key in _keys_of(finals, env, pen, kern):
            if np.isfinite(finals[key]["eval"]).any():
                by_task.setdefault((env, key_point(key)), {})[(pen, kern)] = finals[key]["steps"]
    comparisons = {}
    for (env, point), d in by_task.items():
        if len(d) < 2:
            continue
        env_rows = [
            r
            for r in rows
            if r["env"] == env and (r["penalty"], r["kernel"]) in d and point_of(r, swept) == point
        ]
        step = common_eval_step(env_rows, swept)
        if step is not None:
            env_rows = [r for r in env_rows if int(_f(r["step"])) <= step]
        capped = final_returns(env_rows, swept=swept)
        # One CIM kernel per comparison: the last one listed.
        pens = {}
        for pen, kern in d:
            f = capped[(env, pen, kern, point) if point else (env, pen, kern)]
            pens[pen] = dict(zip(f["seeds"], f["eval"], strict=True))
        comp = stats.compare_penalties(pens, bounds=table.get(env), margin=MARGINS.get(env))
        comp["step"] = step
        comp["short_of"] = step is not None and any(steps > step for steps in d.values())
        comparisons[task_name(env, point)] = comp
    stats.holm_comparisons(comparisons.values())  # the sweep's report: one family
    for name, comp in comparisons.items():
        sentence = stats.describe_comparison(name, comp)
        if comp.pop("short_of"):
            sentence = sentence[:-1] + f" (compared at {comp['step']:,} steps, the common budget)."
        comp["sentence"] = sentence
    return comparisons


def recorded_swept(out_dir) -> list[str]:
    """The swept fields a sweep recorded in ``out_dir/config.json`` (``[]``: none, or no
    record)."""
    path = os.path.join(os.fspath(out_dir), "config.json")
    if not os.path.exists(path):
        return []
    grid = load_json(path).get("grid") or {}
    return list(grid.get("axes") or {})


def _entry_point(s) -> tuple:
    return tuple((s.get("grid_point") or {}).items())


def claim_of(summary, bounds=None):
    """:func:`~cimppo_jax.analysis.aggregate.aggregate_claim` of a summary whose grid points
    count as tasks of their own (``"env [alpha=0.1]"``, with the env's bounds)."""
    if not any(_entry_point(s) for s in summary):
        return aggregate_claim(summary, bounds)
    table = TASK_BOUNDS if bounds is None else bounds
    tasks = [dict(s, env=task_name(s["env"], _entry_point(s))) for s in summary]
    pairs = zip(summary, tasks, strict=True)
    named = {t["env"]: table[s["env"]] for s, t in pairs if s["env"] in table}
    return aggregate_claim(tasks, {**table, **named})


def _extreme(values, fn) -> float:
    v = _finite(values)
    return float(fn(v)) if v.size else float("nan")


def summarize(out_dir, cells, plots: bool = True, bounds=None, swept=None):
    """Writes ``summary.json`` and the curves of ``out_dir``; returns (summary, comparisons).

    ``summary`` has one entry per cell of ``cells`` with rows: its per-seed final returns
    (each at its own last evaluation), their mean, t 95% CI half-width (computed from 2
    seeds on: the table shows it only where :func:`final_return_display` says so, named in
    ``final_return_display``), min and max, the training return, and the task's comparison
    (:func:`compare_tasks`). The returned values keep NaN where a
    number is missing; ``summary.json`` holds ``null`` there. ``claim.json`` holds the
    penalties compared across tasks (:func:`cimppo_jax.analysis.aggregate.aggregate_claim`,
    ``null`` when no task compares two penalties). ``curves.png`` has every cell's
    deterministic evaluation return beside its training return against steps;
    ``curves_episodes.png`` the host adapter's (Gymnasium) cells' training return
    against episodes (:func:`cimppo_jax.analysis.plots.episode_plots`). ``bounds``:
    ``{env: (random, max)}`` instead of :data:`cimppo_jax.analysis.aggregate.TASK_BOUNDS`.
    ``swept``: the fields of a hyper-parameter grid (default: those ``out_dir/config.json``
    records); each point of a cell is an entry of its own, with ``grid_point``
    (``{field: value}``), a task of its own in the comparisons and a curve of its own.
    """
    out_dir = os.fspath(out_dir)
    swept = recorded_swept(out_dir) if swept is None else list(swept)
    rows = read_rows(out_dir)
    finals = final_returns(rows, swept=swept)
    summary = []
    for _, env, pen, kern in cells:
        for key in _keys_of(finals, env, pen, kern):
            f = finals[key]
            mean, half = stats.mean_ci95(f["eval"])
            tmean, thalf = stats.mean_ci95(f["train"])
            entry = {"env": env, "penalty": pen, "kernel": kern}
            if key_point(key):
                entry["grid_point"] = dict(key_point(key))
            summary.append(
                {
                    **entry,
                    "seeds": f["seeds"],
                    "steps": f["steps"],
                    "final_return_mean": mean,
                    "final_return_ci95": half,
                    "final_return_step": f["eval_step"],
                    "final_return_per_seed": f["eval"],
                    "final_return_min": _extreme(f["eval"], np.min),
                    "final_return_max": _extreme(f["eval"], np.max),
                    "final_return_display": final_return_display(
                        f["eval"], half, RETURN_RANGES.get(env)
                    ),
                    "final_train_return_mean": tmean,
                    "final_train_return_ci95": thalf,
                }
            )
    comparisons = compare_tasks(rows, cells, bounds, swept=swept)
    for s in summary:
        task = task_name(s["env"], _entry_point(s))
        if task in comparisons:
            s["task_comparison"] = comparisons[task]
    write_json(os.path.join(out_dir, "summary.json"), summary)
    write_json(os.path.join(out_dir, "claim.json"), claim_of(summary, bounds))
    if rows and plots:
        plot_curves(rows, os.path.join(out_dir, "curves.png"), swept=swept)
        counted = {c[1] for c in cells if get_trainer(c[0]).episode_curves}
        episode_plots(rows, out_dir, counted, swept=swept)
    return summary, comparisons


def final_return_display(values, half, return_range=None) -> str:
    """What the table shows beside a mean final return: :data:`T_INTERVAL` (``mean +-
    half``), :data:`PER_SEED` or :data:`MIN_MAX`.

    Under :data:`MIN_SEEDS_FOR_INTERVAL` finite seeds: the per-seed values. Else the 95% t
    interval, unless it is wider than ``return_range`` (``(low, high)``; ``None`` or an
    unbounded side: no such check), then the seeds' min and max.
    """
    v = _finite(values)
    if v.size < MIN_SEEDS_FOR_INTERVAL:
        return PER_SEED
    if half is None or not np.isfinite(half):
        return MIN_MAX
    if return_range is not None and 2 * half > float(return_range[1]) - float(return_range[0]):
        return MIN_MAX
    return T_INTERVAL


def _num(x) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.1f}"


def _cell(entry, return_range) -> tuple[str, str | None]:
    # (the table's text, what it shows: T_INTERVAL, PER_SEED, MIN_MAX or None, no spread)
    mean = entry["final_return_mean"]
    if mean is None or not np.isfinite(mean):
        return "n/a", None
    values = [np.nan if x is None else x for x in entry.get("final_return_per_seed") or []]
    if not values:  # a summary written before per-seed values were kept: the mean alone
        return f"{mean:.1f}", None
    half = entry["final_return_ci95"]
    shown = final_return_display(values, half, return_range)
    if shown == T_INTERVAL:
        return f"{mean:.1f} ± {half:.1f}", shown
    if shown == MIN_MAX:
        v = _finite(values)
        return f"{mean:.1f} [min {v.min():.1f}, max {v.max():.1f}]", shown
    if len(values) == 1:
        return f"{mean:.1f} (1 seed)", shown
    return f"{mean:.1f} (seeds {', '.join(map(_num, values))})", shown


def final_return_cell(entry, return_range=None) -> str:
    """A summary entry's final return as the table prints it: ``"998.2 ± 1.4"`` (a 95% t
    interval, :data:`MIN_SEEDS_FOR_INTERVAL` seeds or more, no wider than the return range),
    ``"475.0 (seeds 1000.0, -50.0)"`` (fewer seeds), ``"61.0 [min 2.0, max 1000.0]"`` (a t
    interval wider than the task's return range), ``"n/a"`` (no evaluation)."""
    return _cell(entry, return_range)[0]


def format_table(summary, comparisons, bounds=None, ranges=None) -> str:
    """The results table of a summary, one sentence per task's comparison, then the claim
    across tasks (:func:`cimppo_jax.analysis.aggregate.aggregate_claim`, as in
    ``claim.json``) where a task compares two penalties. A grid's entries get a column
    with their point (``alpha=0.1``).

    A final return is shown by :func:`final_return_cell`: its 95% t interval only with
    :data:`MIN_SEEDS_FOR_INTERVAL` seeds or more and no wider than the task's return range
    (``ranges``: ``{env: (low, high)}`` instead of :data:`RETURN_RANGES`), else the seeds'
    values or min and max; one line under the table says so, and that a comparison
    needs more seeds."""
    ranges = RETURN_RANGES if ranges is None else ranges
    labels = [point_label(_entry_point(s)) for s in summary]
    width = max(map(len, labels), default=0)
    width = max(width, len("grid point")) if width else 0
    grid = f" {'grid point':<{width}}" if width else ""
    head = (
        f"{'env':<28} {'penalty':<8} {'kernel':<13}{grid} {'seeds':>5} {'steps':>10}  final return"
    )
    lines = [head, "-" * len(head)]
    shown = set()
    for s, label in zip(summary, labels, strict=True):
        cell, how = _cell(s, ranges.get(s["env"]))
        shown.add(how)
        point = f" {label:<{width}}" if width else ""
        lines.append(
            f"{s['env']:<28} {s['penalty']:<8} {s['kernel']:<13}{point} {len(s['seeds']):>5} "
            f"{s['steps']:>10}  {cell}"
        )
    if PER_SEED in shown:
        lines.append(
            f"Under {MIN_SEEDS_FOR_INTERVAL} seeds: per-seed values, no interval; "
            "a comparison of penalties needs more seeds (--seeds 5)."
        )
    if MIN_MAX in shown:
        lines.append(
            "[min, max]: the seeds' range, where the t interval is wider than the return range."
        )
    lines += [c["sentence"] for c in comparisons.values()]
    claim = claim_of(summary, bounds) if comparisons else None
    if claim is not None:
        lines.append(claim["sentence"])
    return "\n".join(lines)


def load_json(path):
    """The JSON in ``path``; ``ValueError`` (one line) if it is missing or unreadable."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"cannot read {path}: {e}") from e


def load_record(out_dir) -> dict:
    """``out_dir/config.json``: what a sweep ran (its arguments and resolved configs)."""
    return load_json(os.path.join(os.fspath(out_dir), "config.json"))


def merge_runs(sources, out_dir, vary=("penalty",), order=PENALTY_ORDER) -> str:
    """Merges run directories that differ only in ``vary`` into ``out_dir``; returns it.

    Each source needs ``metrics.csv`` and ``config.json``; their ``args`` must agree in
    everything but the keys in ``vary`` (else ``ValueError`` naming the keys: their
    comparison would not be fair). Writes ``metrics.csv`` (the rows of all sources),
    ``sources.json`` and, by :func:`summarize`, ``summary.json`` and the curves, whose
    comparison is taken at the budget all sources reached. Cells are sorted by
    ``order`` of their penalty. A source's kind is read from its recorded cells (runs
    recorded before cells were: ``"gym"``).
    """
    sources = [os.fspath(d) for d in sources]
    if not sources:
        raise ValueError("merge_runs needs at least one source directory")
    settings, kinds, swept = {}, {}, {}
    for d in sources:
        record = load_record(d)
        swept.update(dict.fromkeys(recorded_swept(d)))
        settings[d] = {k: v for k, v in record.get("args", {}).items() if k not in vary}
        for c in record.get("cells", []):
            kinds[(c["env"], c["penalty"], c["kernel"])] = c["kind"]
    first = sources[0]
    for d in sources[1:]:
        diff = sorted(
            k
            for k in settings[d].keys() | settings[first].keys()
            if settings[d].get(k) != settings[first].get(k)
        )
        if diff:
            raise ValueError(
                f"cannot merge {d!r} with {first!r}: they differ in {diff}, "
                f"not only in {list(vary)}"
            )
    os.makedirs(out_dir, exist_ok=True)
    rows, fields = [], {}
    for d in sources:
        # Penalties log columns of their own (KL's ``kl_after_update``): the union, empty
        # where a source has no such column.
        with open(os.path.join(d, "metrics.csv"), newline="") as f:
            fields.update(dict.fromkeys(next(csv.reader(f), [])))
        rows += read_rows(d)
    tmp = os.path.join(out_dir, "metrics.csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fields))
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, os.path.join(out_dir, "metrics.csv"))
    write_json(
        os.path.join(out_dir, "sources.json"),
        {"merged_from": sources, "note": "derived: rewritten from the sources by each merge"},
    )
    ids = list(dict.fromkeys((r["env"], r["penalty"], r["kernel"]) for r in rows))
    cells = [(kinds.get(i, "gym"), *i) for i in ids]
    cells.sort(key=lambda c: order.index(c[2]) if c[2] in order else len(order))
    summarize(out_dir, cells, swept=list(swept))
    return out_dir
