"""Rows of per-update metrics, and strict JSON for them and for checkpoint metadata.

A row is a flat dict: the run's identifying columns first (in the backend's order), then
``seed`` and ``update``, then the metrics in the order the backend returned them. Loggers
rely on that order: the columns before ``seed`` name the run (see :func:`split_row`).
"""

from __future__ import annotations

import math

import numpy as np

#: The columns every row has between the identifying columns and the metrics.
ROW_KEYS = ("seed", "update")


def _scalar(v):
    """A Python scalar for a row cell: ``str`` kept, integers as ``int``, NaN as ``None``."""
    if isinstance(v, str):
        return v
    a = np.asarray(v)
    if np.issubdtype(a.dtype, np.integer):
        return int(a)
    v = float(a)
    return None if math.isnan(v) else v


def rows_from_chunk(metrics: dict, seeds, first_update: int, ids: dict, extra=None) -> list:
    """Rows (one per seed per update, update-major) from a chunk of metrics ``[S, K]``."""
    arrays = {k: np.asarray(v) for k, v in metrics.items()}
    if extra:
        arrays.update({k: np.asarray(v) for k, v in extra.items()})
    num_seeds, num_updates = next(iter(arrays.values())).shape[:2]
    rows = []
    for k in range(num_updates):
        for s in range(num_seeds):
            row = dict(ids, seed=int(seeds[s]), update=first_update + k + 1)
            row.update({name: _scalar(a[s, k]) for name, a in arrays.items()})
            rows.append(row)
    return rows


def split_row(row: dict):
    """``(ids, seed, update, metrics)`` of a row built by :func:`rows_from_chunk`."""
    keys = list(row)
    if "seed" not in row or "update" not in row:
        raise ValueError(f"a row needs 'seed' and 'update' columns, got {keys}")
    cut = keys.index("seed")
    ids = {k: row[k] for k in keys[:cut]}
    metrics = {k: row[k] for k in keys[cut:] if k not in ROW_KEYS}
    return ids, row["seed"], row["update"], metrics


def run_name(ids: dict) -> str:
    """The run's name: its identifying values joined by ``_`` (path separators replaced)."""
    name = "_".join(str(v) for v in ids.values())
    return name.replace("/", "-").replace("\\", "-") or "run"


def to_json(obj):
    """``obj`` with NumPy values as Python ones and NaN or infinity as ``None``.

    ``json.dumps(to_json(obj), allow_nan=False)`` is then strict JSON (no bare ``NaN``).
    Tuples become lists, as a JSON round trip would make them.
    """
    if isinstance(obj, dict):
        return {str(k): to_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_json(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj
