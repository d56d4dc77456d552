"""Running observation normaliser as a pure pytree (Welford / Chan et al. parallel update)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RunningStats:
    """Count, mean and sum of squared deviations (``M2``) of everything seen so far."""

    count: jax.Array
    mean: jax.Array
    m2: jax.Array

    @property
    def var(self):
        return self.m2 / jnp.maximum(self.count, 1.0)

    @property
    def std(self):
        return jnp.sqrt(self.var)


def init_running_stats(shape) -> RunningStats:
    """Empty statistics for observations of shape ``shape``."""
    shape = tuple(shape) if not isinstance(shape, int) else (shape,)
    return RunningStats(jnp.zeros(()), jnp.zeros(shape), jnp.zeros(shape))


def update_running_stats(stats: RunningStats, batch, weights=None, axis_name=None) -> RunningStats:
    """Merges a batch ``[..., *shape]`` into ``stats`` (Chan et al.'s pairwise update).

    ``weights`` (shape ``batch.shape[:-len(shape)]``, optional) masks rows out.
    ``axis_name`` (optional): the batch is sharded over this mapped axis; the shards'
    moments are pooled first, so every shard ends with the statistics of the whole batch.
    """
    feat_ndim = stats.mean.ndim
    batch = batch.reshape((-1,) + batch.shape[batch.ndim - feat_ndim :])
    w = jnp.ones(batch.shape[0]) if weights is None else weights.reshape(-1).astype(batch.dtype)
    w = w.reshape((-1,) + (1,) * feat_ndim)
    n_b = jnp.sum(w)
    mean_b = jnp.sum(w * batch, axis=0) / jnp.maximum(n_b, 1.0)
    m2_b = jnp.sum(w * (batch - mean_b) ** 2, axis=0)
    if axis_name is not None:
        n_all = jax.lax.psum(n_b, axis_name)
        mean_all = jax.lax.psum(n_b * mean_b, axis_name) / jnp.maximum(n_all, 1.0)
        m2_b = jax.lax.psum(m2_b + n_b * (mean_b - mean_all) ** 2, axis_name)
        n_b, mean_b = n_all, mean_all
    n = stats.count + n_b
    delta = mean_b - stats.mean
    mean = stats.mean + delta * n_b / jnp.maximum(n, 1.0)
    m2 = stats.m2 + m2_b + delta**2 * stats.count * n_b / jnp.maximum(n, 1.0)
    return RunningStats(n, mean, m2)


def normalize(stats: RunningStats, x, clip=10.0, eps=1e-8):
    """``clip((x - mean) / sqrt(var + eps), -clip, clip)``; identity-like before any data."""
    std = jnp.where(stats.count > 0, jnp.sqrt(stats.var + eps), 1.0)
    return jnp.clip((x - stats.mean) / std, -clip, clip)
