"""Stops a run on the first non-finite guarded metric or parameter, naming the update."""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np


class NonFiniteError(FloatingPointError):
    """A guarded metric (a loss) or a parameter became NaN or infinite.

    Attributes:
      update: the first update (1-based) whose guarded metrics or parameters are not
        finite; ``None`` when raised without one.
      names: the guarded metrics that were not finite (empty: the parameters).
    """

    def __init__(self, message: str, update: int | None = None, names: Sequence[str] = ()):
        super().__init__(message)
        self.update = update
        self.names = tuple(names)


def check_finite(
    metrics: dict, params, first_update: int, last_good: str, names: Sequence[str] = ()
) -> None:
    """Raises :class:`NonFiniteError` naming the first bad update (metrics ``[S, K]``).

    ``names`` are the metrics that must stay finite (others, such as the mean return of
    the episodes that ended, may legitimately be NaN). ``first_update`` is the update
    index of ``metrics[..., 0]``; ``last_good`` says where the last good checkpoint is.
    """
    bad = np.zeros(np.shape(next(iter(metrics.values())))[-1], bool)
    found = []
    for name in names:
        if name in metrics:
            finite = np.isfinite(np.asarray(metrics[name]))
            finite = finite.reshape(-1, finite.shape[-1]).all(axis=0)
            if not finite.all():
                found.append(name)
            bad |= ~finite
    params_ok = bool(jax.tree.reduce(lambda a, x: a & bool(jnp.all(jnp.isfinite(x))), params, True))
    if bad.any() or not params_ok:
        idx = int(np.argmax(bad)) if bad.any() else len(bad) - 1
        what = ", ".join(found) if found else "parameters"
        update = first_update + idx + 1
        raise NonFiniteError(
            f"non-finite {what} at update {update}; stopping. "
            f"The last good checkpoint is kept: {last_good}",
            update=update,
            names=found,
        )
