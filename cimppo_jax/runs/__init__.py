"""Run bookkeeping shared by the Brax runner and the Gymnasium host adapter."""

from cimppo_jax.runs.checkpoint import Checkpointer
from cimppo_jax.runs.guard import NonFiniteError, check_finite
from cimppo_jax.runs.metrics import METRIC_COLUMNS, MetricsLog, rows_from_chunk

__all__ = [
    "METRIC_COLUMNS",
    "Checkpointer",
    "MetricsLog",
    "NonFiniteError",
    "check_finite",
    "rows_from_chunk",
]
