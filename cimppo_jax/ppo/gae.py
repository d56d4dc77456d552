"""Generalised Advantage Estimation with separate termination and truncation (eq. 4, 7)."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp


def gae(rewards, values, next_values, terminated, truncated, gamma, lam):
    """GAE(gamma, lambda) over a time-major rollout ``[T, ...]``, by a reverse ``lax.scan``.

    ``delta_t = r_t + gamma (1 - term_t) V(s'_t) - V(s_t)`` (the TD residual of eq. 4, 7) and
    ``A_t = delta_t + gamma lam (1 - done_t) A_{t+1}`` with ``done = term | trunc``.

    ``next_values[t]`` is V of the true next observation ``s'_t`` (the final observation
    when the episode ended there, not the reset one). A termination means no bootstrap; a
    truncation (time limit) bootstraps from ``next_values[t]`` but cuts the lambda-trace,
    since ``t + 1`` belongs to another episode. With ``lam = 1`` and no episode end this is
    the discounted return (eq. 1) bootstrapped at the end of the window, minus ``V`` (the
    paper's estimator, docs/PAPER.md, section 9).

    Args:
      rewards, values, next_values: float arrays ``[T, ...]``, all of one shape.
      terminated, truncated: bool (or 0/1) arrays of that shape.
      gamma, lam: discount and trace decay.

    Returns:
      ``(advantages, returns)`` with ``returns = advantages + values``.
    """
    # Trace-time checks (no runtime cost): a [T] reward against [T, N] values would
    # broadcast silently, and integer values would make the scan carry an int.
    chex.assert_equal_shape(
        [rewards, values, next_values, terminated, truncated],
        custom_message="gae: rewards, values, next_values, terminated, truncated must share "
        "one time-major shape [T, ...]",
    )
    chex.assert_axis_dimension_gteq(
        values, 0, 1, custom_message="gae: the leading (time) axis needs T >= 1 steps"
    )
    chex.assert_type(
        [rewards, values, next_values], float, custom_message="gae: rewards and values are floats"
    )
    terminated = terminated.astype(values.dtype)
    done = jnp.maximum(terminated, truncated.astype(values.dtype))
    deltas = rewards + gamma * (1.0 - terminated) * next_values - values
    discounts = gamma * lam * (1.0 - done)

    def step(carry, xs):
        delta, discount = xs
        adv = delta + discount * carry
        return adv, adv

    _, advantages = jax.lax.scan(step, jnp.zeros_like(values[0]), (deltas, discounts), reverse=True)
    return advantages, advantages + values
