"""Stops a run on the first non-finite loss or parameter, naming the update."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

#: Metrics that must stay finite (episode statistics may legitimately be NaN: no episode
#: ended during the rollout).
GUARDED_METRICS = ("policy_loss", "value_loss", "entropy", "approx_kl")


class NonFiniteError(FloatingPointError):
    """A loss or a parameter became NaN or infinite."""


def check_finite(metrics: dict, params, first_update: int, last_good: str) -> None:
    """Raises :class:`NonFiniteError` naming the first bad update (metrics ``[S, K]``).

    ``first_update`` is the update index of ``metrics[..., 0]``; ``last_good`` says where
    the last good checkpoint is.
    """
    bad = np.zeros(np.shape(next(iter(metrics.values())))[-1], bool)
    names = []
    for name in GUARDED_METRICS:
        if name in metrics:
            finite = np.isfinite(np.asarray(metrics[name]))
            finite = finite.reshape(-1, finite.shape[-1]).all(axis=0)
            if not finite.all():
                names.append(name)
            bad |= ~finite
    params_ok = bool(jax.tree.reduce(lambda a, x: a & bool(jnp.all(jnp.isfinite(x))), params, True))
    if bad.any() or not params_ok:
        idx = int(np.argmax(bad)) if bad.any() else len(bad) - 1
        what = ", ".join(names) if names else "parameters"
        raise NonFiniteError(
            f"non-finite {what} at update {first_update + idx + 1}; stopping. "
            f"The last good checkpoint is kept: {last_good}"
        )
