"""A one-line notice when a run's policy stops moving.

A surrogate with a kink at ``pi_new == pi_old`` (the paper's square-root CIM, whose slope at
zero is finite and non-zero for the smooth kernels and infinite for the triangular and
Laplace ones) has a dead zone: when ``alpha`` times that slope exceeds the surrogate's
gradient, the best update is no update, and the policy stays where it started while the
run goes on for hours. The per-update ``approx_kl`` (CleanRL's ``(r - 1) - log r``) shows
it: it sits at float noise. This watches it and says so once; what to change comes from
the backend (its ``frozen_hint``, e.g. :func:`cimppo_jax.penalties.cim.frozen_hint`).
"""

from __future__ import annotations

import numpy as np

#: The per-update approx KL under which a policy counts as not moving (float32 noise of an
#: update that moves nothing is around 1e-7; a learning PPO update is 1e-3 to 1e-2).
FROZEN_KL = 1e-5
#: Consecutive such updates of every row before the notice.
FROZEN_UPDATES = 20


class FrozenPolicyNotice:
    """Counts the consecutive updates in which every row's ``approx_kl`` stayed under
    :data:`FROZEN_KL`; past :data:`FROZEN_UPDATES` of them, :meth:`observe` returns the
    notice once (and ``None`` otherwise)."""

    def __init__(self, hint: str = "", threshold=None, updates=None):
        self.hint = hint
        self.threshold = FROZEN_KL if threshold is None else threshold
        self.updates = FROZEN_UPDATES if updates is None else updates
        self.streak, self.said = 0, False

    def observe(self, metrics: dict, done: int) -> str | None:
        """``metrics``: a chunk's ``{name: [rows, k]}``; ``done``: updates before the chunk."""
        kl = metrics.get("approx_kl")
        if self.said or kl is None:
            return None
        kl = np.asarray(kl, dtype=np.float64)
        moved = np.any(~(np.abs(kl) < self.threshold), axis=tuple(range(kl.ndim - 1)))
        for m in np.atleast_1d(moved):
            self.streak = 0 if m else self.streak + 1
        if self.streak < self.updates:
            return None
        self.said = True
        k = kl.shape[-1]
        return (
            f"note: the policy has not moved for {self.streak} updates (approx KL < "
            f"{self.threshold:g} on every row, updates {done + k - self.streak + 1}-{done + k}): "
            f"the objective holds it at pi_old.{(' ' + self.hint) if self.hint else ''}"
        )
