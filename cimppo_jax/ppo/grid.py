"""Hyper-parameter grids as one program: the traced fields stacked over grid points.

Every traced hyper-parameter (a number field of :class:`~cimppo_jax.ppo.config.Hyperparams`
or of :class:`~cimppo_jax.PenaltyConfig`: learning rates, gamma, ..., alpha, sigma,
epsilon, d_targ, ...) is a pytree leaf, so a grid over them is a ``Hyperparams`` whose
leaves have a leading axis, and ``jax.vmap`` trains every point (times every seed) in one
compiled program. :class:`~cimppo_jax.brax.runner.BraxBackend` takes ``grid={name: values}``.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

import jax
import numpy as np

from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.config import Hyperparams
from cimppo_jax.runs.configio import traced_fields


def grid_names() -> list[str]:
    """The names a grid may sweep: every traced field of Hyperparams and PenaltyConfig."""
    return traced_fields(Hyperparams) + traced_fields(PenaltyConfig)


def grid_points(axes: Mapping[str, Sequence[float]]) -> list[dict[str, float]]:
    """The Cartesian product of ``axes`` (``name -> values``), first axis slowest."""
    valid = grid_names()
    for name, values in axes.items():
        if name not in valid:
            raise ValueError(f"invalid grid field {name!r}; valid choices are {valid}")
        if isinstance(values, (str, bytes)) or not len(values):
            raise ValueError(f"grid field {name!r} needs a non-empty list of numbers")
    names = list(axes)
    return [
        dict(zip(names, map(float, combo), strict=True))
        for combo in itertools.product(*(axes[n] for n in names))
    ]


def with_values(hparams: Hyperparams, point: Mapping[str, float]) -> Hyperparams:
    """``hparams`` with the point's fields replaced (validated, so a bad value raises)."""
    penalty_names = set(traced_fields(PenaltyConfig))
    pen = {k: v for k, v in point.items() if k in penalty_names}
    top = {k: v for k, v in point.items() if k not in penalty_names}
    return hparams.replace(penalty=hparams.penalty.replace(**pen), **top)


def stack_hparams(hparams: Hyperparams, points: Sequence[Mapping[str, float]]) -> Hyperparams:
    """One ``Hyperparams`` whose every traced leaf is an array over ``points``.

    The arrays are float64 NumPy ones, which a jitted program takes as float32 (as it takes
    Python floats) unless x64 is on: the stacked config is validated again when it is
    built, and in float32 a bound such as ``gae_lambda <= 1`` would reject ``1.0``.
    """
    rows = [with_values(hparams, p) for p in points]
    return jax.tree.map(lambda *xs: np.asarray(xs, np.float64), *rows)
