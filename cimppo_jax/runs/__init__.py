"""Run bookkeeping shared by the Brax runner and the Gymnasium host adapter.

:func:`run_loop` drives any :class:`Backend` (a trainer's seed-stacked state, its chunked
training and its evaluation) and hands the rows to :class:`Logger` objects.
"""

from cimppo_jax.runs.backend import Backend
from cimppo_jax.runs.checkpoint import (
    Checkpointer,
    CheckpointRestoreError,
    DamagedCheckpointWarning,
)
from cimppo_jax.runs.guard import NonFiniteError, check_finite
from cimppo_jax.runs.loggers import (
    CSVLogger,
    JSONLLogger,
    Logger,
    TensorBoardLogger,
    WandbLogger,
    default_loggers,
    read_jsonl,
    read_rows,
)
from cimppo_jax.runs.loop import RunOptions, RunResult, run_loop
from cimppo_jax.runs.metrics import rows_from_chunk, run_name, to_json

__all__ = [
    "Backend",
    "CSVLogger",
    "CheckpointRestoreError",
    "Checkpointer",
    "DamagedCheckpointWarning",
    "JSONLLogger",
    "Logger",
    "NonFiniteError",
    "RunOptions",
    "RunResult",
    "TensorBoardLogger",
    "WandbLogger",
    "check_finite",
    "default_loggers",
    "read_jsonl",
    "read_rows",
    "rows_from_chunk",
    "run_loop",
    "run_name",
    "to_json",
]
