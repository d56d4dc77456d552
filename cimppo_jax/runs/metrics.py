"""Per-update metrics to CSV and JSONL (and optionally TensorBoard), resumable.

The CSV has fixed columns (:data:`METRIC_COLUMNS`) so runs of different backends share one
file format; every metric goes to the JSONL file.
"""

from __future__ import annotations

import csv
import json
import math
import os

import numpy as np

ID_COLUMNS = ("env", "penalty", "kernel", "seed")
METRIC_COLUMNS = ID_COLUMNS + (
    "update", "step", "episodes", "episode_return", "episode_length",
    "eval_return", "eval_length", "policy_loss", "value_loss", "entropy",
    "approx_kl", "clip_fraction", "kl", "kl_after_update", "cim", "sigma", "beta",
    "kl_asymmetry", "theorem1_term", "explained_variance", "sps", "wall_time",
)  # fmt: skip


def _scalar(v):
    if isinstance(v, str):
        return v
    a = np.asarray(v)
    if np.issubdtype(a.dtype, np.integer):
        return int(a)
    v = float(a)
    return None if math.isnan(v) else v


def rows_from_chunk(metrics: dict, seeds, first_update: int, ids: dict, extra=None) -> list:
    """Rows (one per seed per update) from a chunk of metrics shaped ``[S, K]``."""
    arrays = {k: np.asarray(v) for k, v in metrics.items()}
    num_seeds, num_updates = next(iter(arrays.values())).shape[:2]
    rows = []
    for k in range(num_updates):
        for s in range(num_seeds):
            row = dict(ids, seed=int(seeds[s]), update=first_update + k + 1)
            row.update({name: _scalar(a[s, k]) for name, a in arrays.items()})
            if extra:
                row.update({name: _scalar(np.asarray(v)[s, k]) for name, v in extra.items()})
            rows.append(row)
    return rows


class MetricsLog:
    """Appends rows to ``metrics.csv`` and ``metrics.jsonl`` in ``out_dir``."""

    def __init__(self, out_dir, tensorboard: bool = False):
        self.out_dir = os.fspath(out_dir)
        os.makedirs(self.out_dir, exist_ok=True)
        self.csv_path = os.path.join(self.out_dir, "metrics.csv")
        self.jsonl_path = os.path.join(self.out_dir, "metrics.jsonl")
        if not os.path.exists(self.csv_path):
            with open(self.csv_path, "w", newline="") as f:
                csv.writer(f).writerow(METRIC_COLUMNS)
        self._tb = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter
            except ImportError as e:
                raise ImportError(
                    "TensorBoard logging needs tensorboardX: pip install 'cimppo-jax[tensorboard]'"
                ) from e
            self._tb = SummaryWriter(os.path.join(self.out_dir, "tensorboard"))

    def write(self, rows) -> None:
        """Appends ``rows`` and flushes them to disk."""
        if not rows:
            return
        with open(self.csv_path, "a", newline="") as f:
            w = csv.DictWriter(f, METRIC_COLUMNS, extrasaction="ignore")
            for row in rows:
                w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in METRIC_COLUMNS})
            f.flush()
            os.fsync(f.fileno())
        with open(self.jsonl_path, "a") as f:
            for row in rows:
                f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())
        if self._tb is not None:
            for row in rows:
                tag = "/".join(str(row[k]) for k in ID_COLUMNS)
                for k, v in row.items():
                    if k not in ID_COLUMNS and isinstance(v, float):
                        self._tb.add_scalar(f"{tag}/{k}", v, row["step"])
            self._tb.flush()

    def truncate(self, ids: dict, after_update: int) -> int:
        """Drops rows of run ``ids`` with ``update > after_update`` (for an exact resume).

        Rows written after the last checkpoint would otherwise appear twice. Returns the
        number of rows dropped. Files are rewritten atomically.
        """
        dropped = 0

        def keep(row):
            if any(str(row.get(k)) != str(v) for k, v in ids.items()):
                return True
            return int(float(row["update"])) <= after_update

        with open(self.csv_path, newline="") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
        kept = [r for r in rows if keep(r)]
        dropped = len(rows) - len(kept)
        if dropped:
            tmp = self.csv_path + ".tmp"
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, METRIC_COLUMNS)
                w.writeheader()
                w.writerows(kept)
            os.replace(tmp, self.csv_path)
        if os.path.exists(self.jsonl_path):
            with open(self.jsonl_path) as f:
                lines = [json.loads(line) for line in f if line.strip()]
            kept_json = [r for r in lines if keep(r)]
            if len(kept_json) != len(lines):
                tmp = self.jsonl_path + ".tmp"
                with open(tmp, "w") as f:
                    f.writelines(json.dumps(r) + "\n" for r in kept_json)
                os.replace(tmp, self.jsonl_path)
        return dropped

    def close(self):
        if self._tb is not None:
            self._tb.close()
