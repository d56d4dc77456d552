"""GAE's bootstrap values from the rollout's own values: the critic on a few rows, not all.

GAE (eq. 4, 7) needs ``V(s'_t)``, the value of the observation after each step. Where the
episode went on, ``s'_t`` is the next step's observation ``s_{t+1}``, whose value the rollout
already computed while acting; only the last step's ``s'_{T-1}`` and the final observations
of the steps a time limit cut need a critic pass of their own (a termination does not
bootstrap at all). An env reaches its time limit at most ``ceil(T / M)`` times in ``T``
steps of episodes cut at ``M`` steps, so that pass is over a fixed ``N x ceil(T / M)`` rows
gathered from the batch, instead of all ``T x N`` (on a 5 x 256 critic, one forward pass in
the update saved: docs/BENCHMARKS.md, "MuJoCo Playground against Brax's trainer").
"""

from __future__ import annotations

import chex
import jax.numpy as jnp


def max_truncations(unroll_length: int, episode_steps: int) -> int:
    """The most time limits one env can reach in ``unroll_length`` consecutive steps of
    episodes cut after ``episode_steps`` steps: ``ceil(T / M)`` (two cuts are ``M`` apart)."""
    if unroll_length < 1 or episode_steps < 1:
        raise ValueError(
            f"unroll_length {unroll_length} and episode_steps {episode_steps} must be >= 1"
        )
    return -(-unroll_length // episode_steps)


def next_values(value_fn, values, next_obs, truncated, max_per_env: int):
    """``V(next_obs[t])`` ``[T, N]`` for GAE (eq. 4, 7) where no episode terminated at ``t``.

    ``values[t]`` is ``V(obs[t])`` as the rollout computed it, and ``next_obs[t]`` equals
    ``obs[t + 1]`` wherever no episode ended at ``t`` (an auto-resetting rollout's
    contract). The result is ``values[t + 1]`` there, ``value_fn`` of the true final
    observation where a time limit cut the episode at ``t`` and of ``next_obs[T - 1]`` at
    the last step. Where an episode terminated it is the next episode's first value, which
    GAE multiplies by zero.

    Args:
      value_fn: ``obs [K, ...] -> V [K]`` with the parameters ``values`` were computed with.
      values: ``[T, N]``.
      next_obs: ``[T, N, ...]``.
      truncated: 0/1 ``[T, N]``: a time limit ended the episode at ``t``.
      max_per_env: at most this many truncations per env in the ``T`` steps
        (:func:`max_truncations`); more would be dropped, so it must be a true bound.
    """
    chex.assert_rank(values, 2)
    chex.assert_equal_shape([values, truncated])
    chex.assert_equal_shape_prefix([values, next_obs], 2)
    t, n = values.shape
    rows = n * max_per_env
    if rows + n >= t * n:  # nothing to save: one pass over every step
        flat = next_obs.reshape((t * n,) + next_obs.shape[2:])
        return value_fn(flat).reshape(t, n).astype(values.dtype)
    last = value_fn(next_obs[-1]).astype(values.dtype)
    shifted = jnp.concatenate([values[1:], last[None]], axis=0).reshape(t * n)
    # Out-of-range fill indices gather a clamped row and are dropped when scattering back.
    (idx,) = jnp.nonzero(truncated.reshape(t * n) > 0, size=rows, fill_value=t * n)
    flat = next_obs.reshape((t * n,) + next_obs.shape[2:])
    cut = value_fn(flat[jnp.minimum(idx, t * n - 1)]).astype(values.dtype)
    return shifted.at[idx].set(cut, mode="drop").reshape(t, n)
