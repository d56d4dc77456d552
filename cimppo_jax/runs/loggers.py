"""Where a run's rows go: CSV, JSONL, TensorBoard and Weights & Biases loggers (the last two
in :mod:`cimppo_jax.runs.dashboards`, imported here).

A logger takes the rows of :func:`cimppo_jax.runs.metrics.rows_from_chunk` (identifying
columns, ``seed``, ``update``, then the metrics) and has three methods:

* ``write(rows)``: stores them (on disk before it returns, for the file loggers);
* ``truncate(ids, after_update) -> int``: forgets rows of run ``ids`` past
  ``after_update``, before a resume replays them; returns how many it dropped (the
  file loggers warn if the run's rows end before ``after_update``: rows lost);
* ``close()``.

The file loggers are append-only and survive a kill at any byte: every row ends with a
newline and is flushed to disk before the checkpoint of its update is written, so an
unterminated last line is a torn row of an update that a resume replays. It is dropped
(with a warning) before the next write and by the readers, never glued to the next row.
"""

from __future__ import annotations

import csv
import io
import json
import os
import warnings
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Protocol, runtime_checkable

from cimppo_jax.runs.dashboards import TensorBoardLogger, WandbLogger
from cimppo_jax.runs.metrics import to_json

__all__ = [
    "CSVLogger",
    "JSONLLogger",
    "LOGGERS",
    "Logger",
    "TensorBoardLogger",
    "WandbLogger",
    "default_loggers",
    "read_header",
    "read_jsonl",
    "read_rows",
    "register_logger",
]


@runtime_checkable
class Logger(Protocol):
    """Receives a run's rows; see the module docstring."""

    def write(self, rows: list) -> None: ...

    def truncate(self, ids: dict, after_update: int) -> int: ...

    def close(self) -> None: ...


# ---------------------------------------------------------------------------------------
# Append-only text files.


def _complete_text(path) -> tuple[str, int]:
    """The text of ``path`` up to its last newline, and the number of bytes after it."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.rfind(b"\n") + 1
    return data[:end].decode("utf-8"), len(data) - end


def _torn_bytes(path) -> int:
    """How many bytes follow the last newline of ``path`` (reads only the file's tail)."""
    with open(path, "rb") as f:
        end = f.seek(0, os.SEEK_END)
        pos = end
        while pos > 0:
            start = max(0, pos - 4096)
            f.seek(start)
            block = f.read(pos - start)
            i = block.rfind(b"\n")
            if i >= 0:
                return end - (start + i + 1)
            pos = start
        return end


def _drop_torn_tail(path) -> None:
    """Cuts an unterminated last line off ``path`` (a row torn by a kill), warning."""
    if not os.path.exists(path):
        return
    torn = _torn_bytes(path)
    if torn:
        os.truncate(path, os.path.getsize(path) - torn)
        warnings.warn(f"{path}: dropped a torn last line ({torn} bytes)", stacklevel=3)


def _replace_atomically(path, text: str) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _append(path, text: str) -> None:
    with open(path, "a", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def _matches(row: dict, ids: dict) -> bool:
    return all(str(row.get(k)) == str(v) for k, v in ids.items())


def _update_of(row: dict) -> float:
    try:
        return float(row["update"])
    except (KeyError, TypeError, ValueError):
        return float("inf")  # unreadable: treat as past any checkpoint


def _warn_if_short(path, kept: list, ids: dict, after_update: int) -> None:
    """Warns if a seed of run ``ids`` has rows that end before ``after_update``.

    Rows are written before the checkpoint of their update, so a resume at
    ``after_update`` finds them all unless the file lost some (a torn or damaged row of
    an update the checkpoint holds); those rows cannot be replayed: say so.
    """
    last: dict = {}
    for row in kept:
        if _matches(row, ids):
            u = _update_of(row)
            if u != float("inf"):
                seed = str(row.get("seed"))
                last[seed] = max(last.get(seed, 0), int(u))
    short = {s: u for s, u in last.items() if u < after_update}
    if short:
        seeds = ", ".join(f"seed {s} ends at update {u}" for s, u in sorted(short.items()))
        warnings.warn(
            f"{path}: rows lost before this resume at update {after_update} ({seeds})",
            stacklevel=3,
        )


def _csv_cell(v) -> str:
    return "" if v is None else str(v)


def _csv_text(columns, rows, header: bool = False) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if header:
        w.writerow(columns)
    for row in rows:
        w.writerow([_csv_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def read_header(path) -> list | None:
    """The column names of the CSV file ``path``; ``None`` if it has no complete header."""
    if not os.path.exists(path):
        return None
    with open(path, newline="") as f:
        line = f.readline()
    if not line.endswith("\n"):
        return None
    return next(csv.reader([line]))


def read_rows(path) -> list:
    """The rows of a CSV file written by :class:`CSVLogger`, as dicts of strings.

    Tolerates a missing file (no rows) and a torn last line (dropped). A complete line
    with the wrong number of cells (not something this module writes) is skipped with a
    warning.
    """
    if not os.path.exists(path):
        return []
    text, _ = _complete_text(path)
    records = list(csv.reader(io.StringIO(text, newline="")))
    if not records:
        return []
    header, rows = records[0], []
    for i, rec in enumerate(records[1:], start=2):
        if len(rec) != len(header):
            warnings.warn(
                f"{path}: skipped record {i}: {len(rec)} cells, header has {len(header)}",
                stacklevel=2,
            )
            continue
        rows.append(dict(zip(header, rec, strict=True)))
    return rows


def read_jsonl(path) -> list:
    """The rows of a JSONL file written by :class:`JSONLLogger` (torn last line dropped).

    A complete line that is not JSON (not something this module writes) is skipped with a
    warning.
    """
    if not os.path.exists(path):
        return []
    text, _ = _complete_text(path)
    rows = []
    for i, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            warnings.warn(f"{path}: skipped line {i}: not JSON", stacklevel=2)
    return rows


class CSVLogger:
    """Rows to one CSV file whose columns follow the metrics the runs return.

    A new file's header is the first row's columns (identifying columns, ``seed``,
    ``update``, metrics) and then any later column in the order it first appears. When a
    row brings a column the header lacks (another run in the same directory, an evaluation
    column, a resume with more metrics), the file is rewritten atomically with the union of
    the columns, older rows getting empty cells. ``None`` (a NaN) is an empty cell.
    """

    def __init__(self, path):
        self.path = os.fspath(path)

    def write(self, rows) -> None:
        if not rows:
            return
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        _drop_torn_tail(self.path)
        header = read_header(self.path)
        columns = list(header or [])
        for row in rows:
            columns.extend(k for k in row if k not in columns)
        if header is None:
            _replace_atomically(self.path, _csv_text(columns, rows, header=True))
        elif columns != header:  # a new column: rewrite, older rows get empty cells
            old = read_rows(self.path)
            _replace_atomically(self.path, _csv_text(columns, old + list(rows), header=True))
        else:
            _append(self.path, _csv_text(columns, rows))

    def truncate(self, ids: dict, after_update: int) -> int:
        if not os.path.exists(self.path):
            return 0
        _drop_torn_tail(self.path)
        header = read_header(self.path)
        if header is None:
            return 0
        rows = read_rows(self.path)
        kept = [r for r in rows if not (_matches(r, ids) and _update_of(r) > after_update)]
        _warn_if_short(self.path, kept, ids, after_update)
        if len(kept) != len(rows):
            _replace_atomically(self.path, _csv_text(header, kept, header=True))
        return len(rows) - len(kept)

    def close(self) -> None:
        pass


class JSONLLogger:
    """Rows to a JSON Lines file, one strict JSON object a line (``null`` for NaN or inf)."""

    def __init__(self, path):
        self.path = os.fspath(path)

    def write(self, rows) -> None:
        if not rows:
            return
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        _drop_torn_tail(self.path)
        _append(self.path, "".join(json.dumps(to_json(r), allow_nan=False) + "\n" for r in rows))

    def truncate(self, ids: dict, after_update: int) -> int:
        if not os.path.exists(self.path):
            return 0
        _drop_torn_tail(self.path)
        text, _ = _complete_text(self.path)
        kept, kept_rows, dropped = [], [], 0
        for line in text.splitlines(keepends=True):
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                kept.append(line)  # not ours to judge: kept as it is
                continue
            if isinstance(row, dict) and _matches(row, ids) and _update_of(row) > after_update:
                dropped += 1
            else:
                kept.append(line)
                if isinstance(row, dict):
                    kept_rows.append(row)
        _warn_if_short(self.path, kept_rows, ids, after_update)
        if dropped:
            _replace_atomically(self.path, "".join(kept))
        return dropped

    def close(self) -> None:
        pass


def default_loggers(out_dir, tensorboard: bool = False, track=None, config=None, grid=()) -> list:
    """The standard loggers of a run directory.

    ``out_dir/metrics.csv`` and ``out_dir/metrics.jsonl``; with ``tensorboard``, event
    files under ``out_dir/tensorboard``; with ``track``, a :class:`WandbLogger`: ``track``
    is the W&B project name, or a dict of :class:`WandbLogger` arguments (its ``dir``
    defaults to ``out_dir``). ``config`` (a dict, or a function of a row) and ``grid``
    (the swept fields) go to both dashboards: see :mod:`cimppo_jax.runs.dashboards`.
    """
    out_dir = os.fspath(out_dir)
    loggers = [
        CSVLogger(os.path.join(out_dir, "metrics.csv")),
        JSONLLogger(os.path.join(out_dir, "metrics.jsonl")),
    ]
    if track is not None:
        if isinstance(track, str):
            track = {"project": track}
        if not isinstance(track, dict):
            raise ValueError(
                f"track must be None, a W&B project name or a dict of WandbLogger "
                f"arguments, got {track!r}"
            )
    if tensorboard:
        loggers.append(
            TensorBoardLogger(os.path.join(out_dir, "tensorboard"), config=config, grid=grid)
        )
    if track is not None:
        loggers.append(WandbLogger(**{"dir": out_dir, "config": config, "grid": grid, **track}))
    return loggers


_LOGGERS: dict[str, Callable] = {}

#: Loggers the command line can name (``python -m experiments.sweep --logger NAME``):
#: ``name -> factory(out_dir, config=..., grid=...) -> Logger``, ``config`` and ``grid`` as
#: :func:`default_loggers` takes them. A live, read-only view; add one with
#: :func:`register_logger` in the module that defines the logger.
LOGGERS: Mapping[str, Callable] = MappingProxyType(_LOGGERS)


def register_logger(name: str, factory: Callable, *, replace: bool = False) -> Callable:
    """Adds a logger the command line can name; returns ``factory``."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"logger name must be an identifier, got {name!r}")
    if name in _LOGGERS and not replace:
        raise ValueError(f"logger {name!r} is already registered; pass replace=True")
    _LOGGERS[name] = factory
    return factory
