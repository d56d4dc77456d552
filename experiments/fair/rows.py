"""Where a stage's rows are and how far they got: a run directory's one program, or once it
diverged, a run per point (``split.json``, ``diverged.json``)."""

from __future__ import annotations

import os

import numpy as np

from cimppo_jax import analysis

#: In a run directory whose program diverged: its points then run one at a time.
SPLIT_FILE = "split.json"
#: In a one-point run directory whose run diverged: the point's outcome (never rerun).
DIVERGED_FILE = "diverged.json"
#: In a run directory whose seeds run in batches (``--seed-batch``): the batches, each a run
#: directory of its own (:func:`batch_dir`) that can be committed when it finishes.
BATCHES_FILE = "batches.json"


def _f(v):
    return float(v) if v not in (None, "") else float("nan")


def point_of(row, field, values) -> int | None:
    """The index in ``values`` of a row's swept column (float32 on Brax), else ``None``."""
    v = _f(row.get(field))
    for i, x in enumerate(values):
        if np.isclose(v, x, rtol=1e-5, atol=0.0):
            return i
    return None


def _by_run(rows, field, values):
    # {(point index, seed): rows sorted by update}
    out = {}
    for r in rows:
        i = point_of(r, field, values)
        if i is not None:
            out.setdefault((i, int(r["seed"])), []).append(r)
    for rs in out.values():
        rs.sort(key=lambda r: int(r["update"]))
    return out


def point_dir(run_dir, field, value) -> str:
    """The run directory of one point of a split run: ``run_dir/points/<field>=<value>``."""
    return os.path.join(run_dir, "points", f"{field}={value:g}")


def is_split(run_dir) -> bool:
    """Whether ``run_dir``'s program diverged and its points run one at a time instead."""
    return os.path.exists(os.path.join(run_dir, SPLIT_FILE))


def batch_dir(run_dir, seeds) -> str:
    """The run directory of one batch of seeds: ``run_dir/seeds=<first>-<last>``."""
    return os.path.join(run_dir, f"seeds={seeds[0]}-{seeds[-1]}")


def batches_of(run_dir) -> list[list[int]] | None:
    """The seed batches ``run_dir`` runs in (:data:`BATCHES_FILE`), else ``None``."""
    path = os.path.join(run_dir, BATCHES_FILE)
    if not os.path.exists(path):
        return None
    return [list(map(int, b)) for b in analysis.load_json(path)["batches"]]


def seed_batches(seeds, size: int) -> list[list[int]]:
    """``seeds`` in consecutive batches of at most ``size``."""
    seeds = list(seeds)
    return [seeds[i : i + size] for i in range(0, len(seeds), size)]


def runs_of(run_dir, field, values) -> list[tuple[str, list]]:
    """``[(directory, values)]``: where the rows of ``values`` are (see :func:`_run_entry`).

    The one program of ``run_dir``; once it is split, a run per point instead (the rows the
    program logged before it stopped are superseded, and kept); when its seeds run in
    batches, each batch's (each of them a program, or split).
    """
    batches = batches_of(run_dir)
    if batches is not None:
        return [r for b in batches for r in runs_of(batch_dir(run_dir, b), field, values)]
    if is_split(run_dir):
        return [(point_dir(run_dir, field, v), [v]) for v in values]
    return [(run_dir, list(values))]


def stage_rows(run_dir, field, values) -> list[dict]:
    """The rows of ``values`` in ``run_dir`` (its program's, or its points' runs)."""
    return [r for d, _ in runs_of(run_dir, field, values) for r in analysis.read_rows(d)]


def diverged_points(run_dir, field, values) -> dict:
    """``{index in values: record}`` of the points recorded as diverged (``diverged.json``)."""
    out = {}
    for d, vs in runs_of(run_dir, field, values):
        path = os.path.join(d, DIVERGED_FILE)
        if os.path.exists(path) and len(vs) == 1:
            record = analysis.load_json(path)
            out[list(values).index(vs[0])] = {
                k: record.get(k) for k in ("update", "updates_done", "message")
            }
    return out


def run_complete(run_dir, field, values, seeds, num_updates) -> bool:
    """Whether every point of ``values`` in ``run_dir`` is done: each seed's rows reach the
    last update, or the point is recorded as diverged."""
    runs = _by_run(stage_rows(run_dir, field, values), field, values)
    diverged = diverged_points(run_dir, field, values)
    return all(
        i in diverged
        or all((i, s) in runs and int(runs[(i, s)][-1]["update"]) >= num_updates for s in seeds)
        for i in range(len(values))
    )
