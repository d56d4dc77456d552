"""Rows kept beside the run directory (``--keep-rows DIR``): a comparison longer than a
session continues from what was committed.

A run directory (``--out``) does not outlive a session; its finished rows must. With
``--keep-rows DIR`` every finished run (a batch of seeds, a grid entry) has its rows
copied to ``DIR/rows/<stage>/<task>/<entry>/...`` as soon as it finishes (and those that
finished earlier, on the next start), beside ``DIR/config.json`` and the picks files, so
that committing ``DIR`` keeps them. On a fresh clone the same command restores them into an
empty ``--out`` first, and every finished run is then skipped. Nothing is overwritten: a
file already there that differs is left as it is, with one line that names it.
"""

from __future__ import annotations

import filecmp
import os
import shutil

from cimppo_jax import analysis
from experiments.fair.rows import BATCHES_FILE, DIVERGED_FILE, SPLIT_FILE

#: A run directory's files that hold its results (never its checkpoints).
ROW_FILES = ("metrics.csv", "metrics.jsonl", SPLIT_FILE, DIVERGED_FILE, BATCHES_FILE)
#: The comparison's own records at the top of ``--out``.
RECORDS = ("config.json", "picks.json", "transfer_picks.json")
ROWS = "rows"


def copy_new(src: str, dst: str) -> bool:
    """Copies ``src`` to ``dst`` unless ``dst`` exists; one line if it differs. True if
    copied."""
    if os.path.exists(dst):
        if not filecmp.cmp(src, dst, shallow=False):
            print(f"keep-rows: {dst} differs from {src}; left as it is", flush=True)
        return False
    os.makedirs(os.path.dirname(dst) or ".", exist_ok=True)
    tmp = dst + ".tmp"
    shutil.copy2(src, tmp)
    os.replace(tmp, dst)  # a torn copy is never taken for a kept file
    return True


def check_records(keep_dir: str, record: dict, not_compared, flag: str = "--keep-rows") -> None:
    """``ValueError`` (one line, naming ``flag``) if ``keep_dir`` holds another comparison
    than ``record``; nothing is written."""
    from cimppo_jax.runs.configio import dict_diff
    from experiments.fair.record import normalise

    path = os.path.join(keep_dir, "config.json")
    if not os.path.exists(path):
        return
    try:
        saved = normalise(analysis.load_json(path), path)
    except ValueError as e:
        raise ValueError(f"{flag} {keep_dir!r} holds another comparison: {e}") from None
    diffs = dict_diff({k: v for k, v in saved.items() if k not in not_compared}, record)
    if diffs:
        key, a, b = diffs[0]
        raise ValueError(
            f"{flag} {keep_dir!r} holds another comparison: {key} was {a!r}, now {b!r}"
        )


def _copy_records(src_dir: str, dst_dir: str) -> int:
    # The comparison's records (config.json, the picks) that src_dir holds, where dst_dir has none.
    copied = 0
    for name in RECORDS:
        src = os.path.join(src_dir, name)
        if os.path.exists(src):
            copied += copy_new(src, os.path.join(dst_dir, name))
    return copied


def restore(keep_dir: str, out: str) -> int:
    """Copies the kept records and rows into ``out`` where ``out`` has none of them;
    returns how many files were copied."""
    copied = _copy_records(keep_dir, out)
    rows = os.path.join(keep_dir, ROWS)
    for root, _, files in os.walk(rows):
        for name in files:
            if name in ROW_FILES:
                src = os.path.join(root, name)
                copied += copy_new(src, os.path.join(out, os.path.relpath(src, rows)))
    return copied


def keep(out: str, run_dir: str, keep_dir: str) -> int:
    """Copies the records of ``out`` and the row files of the finished ``run_dir`` (its
    point directories and the batches file above it included) into ``keep_dir``; returns
    how many files were copied."""
    copied = _copy_records(out, keep_dir)
    rel = os.path.relpath(run_dir, out)
    parent = os.path.join(out, os.path.dirname(rel))
    batches = os.path.join(parent, BATCHES_FILE)
    if os.path.exists(batches):
        copied += copy_new(
            batches, os.path.join(keep_dir, ROWS, os.path.dirname(rel), BATCHES_FILE)
        )
    for root, dirs, files in os.walk(run_dir):
        dirs[:] = [d for d in dirs if d != "checkpoints"]
        for name in files:
            if name in ROW_FILES:
                src = os.path.join(root, name)
                dst = os.path.join(keep_dir, ROWS, os.path.relpath(src, out))
                copied += copy_new(src, dst)
    return copied
