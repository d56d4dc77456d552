"""Fault injection: stops, torn logs and damaged checkpoints, each resumed and checked.

Example::

    python -m experiments.faults --trials 50 --runner both --out runs/faults

For each runner (``brax``: a tiny inverted_pendulum run of the fused trainer; ``gym``: a
tiny Pendulum-v1 run of the host adapter; both one update per chunk, a checkpoint after
each) it runs one uninterrupted reference and then ``--trials`` trials, each injecting one
fault at a moment drawn from a seeded RNG (the seed is printed):

* ``sigkill``, ``sigterm``, ``sigint``: the signal, sent to a real run in a subprocess
  before its first checkpoint, at a random moment of the run, or while orbax writes a
  checkpoint (a ``*orbax-checkpoint-tmp*`` directory exists);
* ``tear``: a run stops hard right after writing the rows of an update it has not
  checkpointed yet (as a kill mid-write would); the last line of ``metrics.csv`` or
  ``metrics.jsonl`` is then cut at a random byte;
* ``damage``: a run stops cleanly; one file of its latest checkpoint (a data file,
  ``_METADATA``, the JSON metadata, ...) is truncated to a random length or deleted;
* ``stall``: a real run in a subprocess hangs inside a compiled program in the chunk of a
  random update (the watchdog's test injection); it must exit with the stall code and
  leave its stacks (``stall-<time>.txt``) before it is resumed.

Every trial then resumes to the end (``resume=True``, no hand edit) and is checked: the
``(seed, update)`` keys of both log files are contiguous, none missing, none twice, no
glued line; a Brax run's rows equal the reference's bit for bit (every column but ``sps``
and ``wall_time``); a damaged checkpoint that cannot be read is replaced by the one before
with a one-line warning. The table (faults injected, recovered, rows lost, rows
duplicated, per runner and fault kind) is printed and written to ``--out/faults.json``.
"""

from __future__ import annotations

from experiments.faults.cli import build_parser, campaign, format_table, main, schedule, table
from experiments.faults.harness import (
    KINDS,
    NUM_UPDATES,
    REPO,
    RUNNERS,
    SEEDS,
    STALL_TIMEOUT,
    TIMING,
    check_logs,
    checkpoint_dir,
    make_config,
    plain,
    read_logs,
    saved_steps,
    saving,
    set_cache,
    train,
)
from experiments.faults.inject import (
    MOMENTS,
    SIGNALS,
    Crash,
    CrashAfter,
    child_command,
    fallback_ok,
    inject_damage,
    inject_signal,
    inject_stall,
    inject_tear,
    resume,
    run_trial,
)

__all__ = [
    "schedule",
    "campaign",
    "table",
    "format_table",
    "build_parser",
    "main",
    "RUNNERS",
    "KINDS",
    "SEEDS",
    "NUM_UPDATES",
    "TIMING",
    "REPO",
    "STALL_TIMEOUT",
    "set_cache",
    "make_config",
    "train",
    "checkpoint_dir",
    "saved_steps",
    "saving",
    "read_logs",
    "plain",
    "check_logs",
    "SIGNALS",
    "child_command",
    "MOMENTS",
    "inject_signal",
    "Crash",
    "CrashAfter",
    "inject_stall",
    "inject_tear",
    "inject_damage",
    "resume",
    "run_trial",
    "fallback_ok",
]
