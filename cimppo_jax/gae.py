"""Generalised Advantage Estimation with separate termination and truncation."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(rewards, values, next_values, terminated, truncated, gamma, lam):
    """GAE(gamma, lambda) over a time-major rollout ``[T, ...]``, by a reverse ``lax.scan``.

    ``delta_t = r_t + gamma (1 - term_t) V(s'_t) - V(s_t)`` and
    ``A_t = delta_t + gamma lam (1 - done_t) A_{t+1}`` with ``done = term | trunc``.

    ``next_values[t]`` is V of the true next observation ``s'_t`` (the final observation
    when the episode ended there, not the reset one). A termination means no bootstrap; a
    truncation (time limit) bootstraps from ``next_values[t]`` but cuts the lambda-trace,
    since ``t + 1`` belongs to another episode. With ``lam = 1`` and no episode end this is
    the discounted return bootstrapped at the end of the window, minus ``V`` (the paper's
    estimator, NOTES.md section 6).

    Returns:
      ``(advantages, returns)`` with ``returns = advantages + values``.
    """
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
