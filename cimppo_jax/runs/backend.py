"""What :func:`cimppo_jax.runs.loop.run_loop` needs from a trainer: the :class:`Backend`.

The loop knows nothing about the learning algorithm: which metrics must stay finite, which
one the progress bar shows, what identifies a run and which settings a resume must match
all come from the backend.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Protocol, runtime_checkable


@runtime_checkable
class Backend(Protocol):
    """A trainer of ``len(seeds)`` seeds stacked in one state, driven in chunks.

    Attributes:
      num_updates: updates of the whole run.
      steps_per_update: environment steps per update per seed (for steps/s).
      seeds: the seed of each row of the stacked state.
      ids: identifying columns of every row, in order (their values, joined by ``_``,
        name the run's checkpoint folder). Must not use the names ``seed`` or ``update``.
      meta: JSON settings stored with every checkpoint; a resume with any of them
        different is refused.
      guarded_metrics: metrics that must stay finite; the run stops, naming the update,
        on the first NaN or infinity in one of them (or in the parameters).
      progress_metric: the metric the progress bar shows (its mean over seeds, the last
        finite value kept while it is NaN).

      writes_logs: ``False`` in all but one process of a multi-process job, whose loop
        then writes no rows (checkpoints are still written by every process together).
      grid_columns: ``{field: values [S]}``, the swept fields of a grid (a column each).
      frozen_hint: what to change, appended to the one-line note of a policy that stopped
        moving (:mod:`cimppo_jax.runs.frozen`).

    :class:`BackendDefaults` gives the last three and ``policy_spec``/``close`` their
    defaults; a backend subclasses it and defines the rest.
    """

    num_updates: int
    steps_per_update: int
    seeds: Sequence[int]
    ids: dict
    meta: dict
    guarded_metrics: Sequence[str]
    progress_metric: str
    writes_logs: bool
    grid_columns: Mapping
    frozen_hint: str

    def init_state(self):
        """The fresh, seed-stacked state (also the template of a restore)."""
        ...

    def advance(self, state, k: int):
        """``k`` updates: ``(state, {name: array [S, k]})``."""
        ...

    def evaluate(self, state, update: int) -> dict:
        """Deterministic evaluation after ``update`` updates: ``{name: array [S]}``."""
        ...

    def params_of(self, state):
        """The parameters in ``state`` (checked for non-finite values)."""
        ...

    def policy_spec(self):
        """What a policy file of this run needs besides the weights
        (:class:`cimppo_jax.policy.PolicySpec`), or ``None``: the run writes no policy."""
        ...

    def close(self) -> None:
        """Releases what the backend holds (environments, workers); called once, at the end."""
        ...


class BackendDefaults:
    """The defaults of a :class:`Backend`'s members that most trainers share: one process
    writes the logs, no grid, no hint, no policy files, nothing to release."""

    writes_logs: bool = True
    grid_columns: Mapping = MappingProxyType({})
    frozen_hint: str = ""

    def policy_spec(self):
        return None

    def close(self) -> None:
        return None
