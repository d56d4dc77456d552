"""Run bookkeeping shared by the Brax runner and the Gymnasium host adapter.

:func:`run_loop` drives any :class:`Backend` (a trainer's seed-stacked state, its chunked
training and its evaluation) and hands the rows to :class:`Logger` objects.
"""

from cimppo_jax._lazy import lazy_exports

#: The public names, each loaded from its module on first use: importing a module of this
#: package (``runs.configio`` from ``cimppo_jax.policy``) loads nothing else of it.
_EXPORTS = {
    "Backend": "cimppo_jax.runs.backend",
    "BackendDefaults": "cimppo_jax.runs.backend",
    "Checkpointer": "cimppo_jax.runs.checkpoint",
    "CheckpointRestoreError": "cimppo_jax.runs.checkpoint",
    "DamagedCheckpointWarning": "cimppo_jax.runs.checkpoint",
    "NonFiniteError": "cimppo_jax.runs.guard",
    "check_finite": "cimppo_jax.runs.guard",
    "CSVLogger": "cimppo_jax.runs.loggers",
    "JSONLLogger": "cimppo_jax.runs.loggers",
    "Logger": "cimppo_jax.runs.loggers",
    "TensorBoardLogger": "cimppo_jax.runs.loggers",
    "WandbLogger": "cimppo_jax.runs.loggers",
    "default_loggers": "cimppo_jax.runs.loggers",
    "read_jsonl": "cimppo_jax.runs.loggers",
    "read_rows": "cimppo_jax.runs.loggers",
    "RunOptions": "cimppo_jax.runs.loop",
    "RunResult": "cimppo_jax.runs.loop",
    "run_loop": "cimppo_jax.runs.loop",
    "rows_from_chunk": "cimppo_jax.runs.metrics",
    "run_name": "cimppo_jax.runs.metrics",
    "to_json": "cimppo_jax.runs.metrics",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
