"""Which ``metrics.csv`` rows belong together: a run's cell and, in a grid, its point.

A run is identified by ``env``, ``penalty`` and ``kernel``. A hyper-parameter grid
(:mod:`cimppo_jax.ppo.grid`) trains several points in one run, each row carrying the
point's values in a column per swept field (``alpha``, ``epsilon``, ...); the rows of one
point are one group. The swept fields are named by the caller (a sweep records them in
``config.json``): a column's name alone cannot tell, since a metric may share a field's
name (CIM logs the ``sigma`` it used).

A group's key is ``(env, penalty, kernel)``, or ``(env, penalty, kernel, point)`` with
``point = ((field, value), ...)`` for a row of a grid.
"""

from __future__ import annotations

from collections.abc import Sequence


def point_of(row, swept: Sequence[str] = ()) -> tuple:
    """``((field, value), ...)``: the row's values of the ``swept`` fields (``()``: none)."""
    return tuple((n, float(row[n])) for n in swept if row.get(n) not in (None, ""))


def cell_key(row, swept: Sequence[str] = ()) -> tuple:
    """The row's group: ``(env, penalty, kernel)``, plus its point in a grid."""
    key = (row["env"], row["penalty"], row["kernel"])
    point = point_of(row, swept)
    return (*key, point) if point else key


def key_point(key) -> tuple:
    """The point of a group key (``()`` for a run without a grid)."""
    return key[3] if len(key) > 3 else ()


def point_label(point) -> str:
    """``"alpha=0.1, epsilon=0.2"`` (``""`` for no point)."""
    return ", ".join(f"{n}={v:g}" for n, v in point)


def task_name(env: str, point=()) -> str:
    """A task's name in comparisons: the env, and the grid point in brackets."""
    return f"{env} [{point_label(point)}]" if point else env
