"""Grid points reused from an earlier comparison (``--reuse-grid ENTRY=DIR``).

A wider grid need not rerun the points an earlier comparison already ran: when the earlier
comparison in ``DIR`` (a run directory, or a committed one under docs/results with its rows
in ``rows/``) has the same task, trainer, grid seeds and the entry's identical resolved
config and options, every point of the entry's grid that ``DIR`` finished is copied into
this comparison's grid stage as a point of its own (the split layout of
:mod:`experiments.fair.rows`: ``split.json``, ``points/<field>=<value>/``), and only the
other points run. The reuse is named per entry because a config that reads the same can
still train differently after a change of code (the adaptive CIM's start did): the caller
vouches for the entry, the config check catches the rest.
"""

from __future__ import annotations

import csv
import io
import json
import os

from cimppo_jax import analysis
from cimppo_jax.runs.configio import dict_diff
from experiments.fair.record import normalise, run_record, swept
from experiments.fair.rows import SPLIT_FILE, diverged_points, point_dir, point_of, run_complete

#: What must match between the two comparisons' config.json for an entry's rows to be reused.
SAME = ("task", "kind", "grid_seeds")
#: What must match between the entry's Run records (not its grid: the points may differ).
SAME_PER_ENTRY = ("kernel", "config", "options")


def parse_reuse(items, names) -> dict:
    """``--reuse-grid ENTRY=DIR`` (repeatable) as ``{entry: DIR}``; ValueError otherwise."""
    out = {}
    for item in items or ():
        name, sep, path = item.partition("=")
        if not sep or name not in names or not path:
            raise ValueError(
                f"invalid --reuse-grid {item!r}; give ENTRY=DIR with ENTRY one of {names}"
            )
        if name in out:
            raise ValueError(f"invalid --reuse-grid {item!r}: {name} is given twice")
        if not os.path.isfile(os.path.join(path, "config.json")):
            raise ValueError(f"invalid --reuse-grid {item!r}: {path}/config.json does not exist")
        out[name] = path
    return out


def _source_dir(source, entry) -> str:
    committed = os.path.join(source, "rows", "grid", entry)
    return committed if os.path.isdir(committed) else os.path.join(source, "grid", entry)


def check_reuse(record: dict, entry: str, source: str) -> dict:
    """The earlier comparison's record (:func:`~experiments.fair.record.normalise`d) if
    ``entry`` may reuse its grid rows; ValueError (naming the first difference) otherwise."""
    path = os.path.join(source, "config.json")
    saved = analysis.load_json(path)
    try:
        normal = normalise(saved, path)
    except ValueError as e:
        raise ValueError(f"--reuse-grid {entry}={source}: {e}") from None
    if entry not in normal["entries"]:
        raise ValueError(f"--reuse-grid {entry}={source}: that comparison has no entry {entry}")
    was = {k: normal.get(k) for k in SAME}
    was.update({k: run_record(normal, entry).get(k) for k in SAME_PER_ENTRY})
    now = {k: record.get(k) for k in SAME}
    now.update({k: run_record(record, entry).get(k) for k in SAME_PER_ENTRY})
    diffs = dict_diff(was, now)
    if diffs:
        key, a, b = diffs[0]
        raise ValueError(
            f"--reuse-grid {entry}={source}: another setting there, {key} was {a!r}, now {b!r}"
        )
    return normal


def _filtered_csv(path, field, value) -> str:
    with open(path, newline="") as f:
        records = list(csv.reader(f))
    header, body = records[0], records[1:]
    col = header.index(field)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in body:
        if len(r) == len(header) and point_of({field: r[col]}, field, [value]) == 0:
            w.writerow(r)
    return buf.getvalue()


def _filtered_jsonl(path, field, value) -> str:
    lines = []
    with open(path) as f:
        for line in f:
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if point_of(row, field, [value]) == 0:
                lines.append(line if line.endswith("\n") else line + "\n")
    return "".join(lines)


def _write(path, text) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def reuse_grid(plan, entry, source) -> list:
    """Copies the points of ``entry``'s grid that ``source`` finished into ``plan.out``'s
    grid stage (split layout) and returns their values; nothing if that stage has begun."""
    e = plan.entry(entry)
    run_dir = os.path.join(plan.out, "grid", entry)
    if os.path.exists(run_dir):
        return []  # begun (or reused) earlier: its own rows decide
    saved = check_reuse(plan.record, entry, source)
    src = _source_dir(source, entry)
    src_values = swept(saved, entry)[1]
    shared = [v for v in e.values if point_of({e.field: v}, e.field, src_values) is not None]
    # Finished points only (a diverged one runs again here).
    done = [
        v
        for v in shared
        if run_complete(src, e.field, [v], plan.grid_seeds, e.config.num_updates)
        and not diverged_points(src, e.field, [v])
    ]
    if not done:
        return []
    os.makedirs(run_dir)
    for v in done:
        d = point_dir(run_dir, e.field, v)
        os.makedirs(d)
        src_run = (
            point_dir(src, e.field, v) if os.path.exists(os.path.join(src, SPLIT_FILE)) else src
        )
        _write(
            os.path.join(d, "metrics.csv"),
            _filtered_csv(os.path.join(src_run, "metrics.csv"), e.field, v),
        )
        jsonl = os.path.join(src_run, "metrics.jsonl")
        if os.path.exists(jsonl):
            _write(os.path.join(d, "metrics.jsonl"), _filtered_jsonl(jsonl, e.field, v))
    analysis.write_json(
        os.path.join(run_dir, SPLIT_FILE),
        {
            "field": e.field,
            "values": list(e.values),
            "reason": f"points {done} reused from {source} (--reuse-grid); the others run "
            "one at a time",
        },
    )
    return done
