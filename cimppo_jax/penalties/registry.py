"""The table of PPO surrogates: a penalty's name -> what it computes and how it adapts.

Every policy penalty of the project is one :class:`Penalty` registered here by its own
module (:mod:`cimppo_jax.penalties.clip`, ``.kl``, ``.cim``). ``PenaltyConfig(penalty=name)``
validates ``name`` against this table, :func:`cimppo_jax.policy_loss` calls the entry's
``objective`` and the shared update calls its ``adapt`` once per update. A new penalty is a
module that calls :func:`register_penalty` and one import line in
``cimppo_jax/penalties/__init__.py``; nothing else dispatches on penalty names.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from types import MappingProxyType

import chex
import jax


@dataclasses.dataclass(frozen=True)
class PolicyTerms:
    """Per-sample quantities of one minibatch that a surrogate may use (trace-time bundle).

    Attributes:
      ratio: ``pi_new(a|s) / pi_old(a|s)``, ``[B]``.
      advantages: ``[B]`` (standardised if the PPO config says so).
      mean_old, std_old, mean_new, std_new: the two diagonal Gaussians, ``[B, d]``; the old
        ones carry no gradient.
      kl: ``KL(pi_old(.|s) || pi_new(.|s))`` per state, ``[B]``.
      cim: the configured ``policy_cim(old, new)`` per state, ``[B]``.
      coef: the adaptive coefficient carried between updates (KL-PPO's beta, the adaptive
        CIM's alpha), a scalar.
      key: PRNG key of this minibatch (for sampled estimators).
    """

    ratio: jax.Array
    advantages: jax.Array
    mean_old: jax.Array
    std_old: jax.Array
    mean_new: jax.Array
    std_new: jax.Array
    kl: jax.Array
    cim: jax.Array
    coef: jax.Array
    key: jax.Array | None = None


@dataclasses.dataclass(frozen=True)
class Penalty:
    """One PPO surrogate.

    Attributes:
      name: the name ``PenaltyConfig.penalty`` takes.
      objective: ``objective(config, terms) -> scalar`` to maximise (a batch mean).
      fields: the :class:`~cimppo_jax.PenaltyConfig` fields the surrogate reads (shown in
        results tables and ``--help``; the others are ignored by this penalty).
      summary: one line, with the paper's equation numbers.
      adapt: ``adapt(config, coef, value) -> coef``, the per-update adaptation of the
        carried coefficient, or ``None``. ``value`` is the batch mean of ``adapt_statistic``
        between the policies before and after the update.
      adapt_statistic: ``(config, mean_old, std_old, mean_new, std_new) -> [...]``, one
        value per state (the Gaussians are ``[..., d]``); used with ``adapt``.
      adapt_metric: the metric name under which that mean is logged.
      init: ``init(config, action_size) -> scalar``, the carried coefficient's value before
        the first update (``action_size``: the policy's ``d``), or ``None`` for
        ``config.init_beta`` (KL-PPO's beta, Table III: 0.5).
      diagnostics: ``diagnostics(config, terms) -> {name: scalar}``, extra batch-mean metrics
        of this penalty (beside the ones every penalty reports), or ``None``.
      tuning: ``(field, values)``: the coefficient an equal-budget comparison tunes and its
        grid (``experiments.fair``), or ``None`` to leave the penalty out of it.
    """

    name: str
    objective: Callable
    fields: tuple[str, ...] = ()
    summary: str = ""
    adapt: Callable | None = None
    adapt_statistic: Callable | None = None
    adapt_metric: str = ""
    diagnostics: Callable | None = None
    tuning: tuple[str, tuple[float, ...]] | None = None
    init: Callable | None = None

    def initial_coef(self, config, action_size: int):
        """The carried coefficient before the first update of a policy of ``action_size``
        actions (``init``, else ``init_beta``)."""
        return config.init_beta if self.init is None else self.init(config, action_size)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"penalty name must be an identifier, got {self.name!r}")
        if (self.adapt is None) != (self.adapt_statistic is None):
            raise ValueError(f"penalty {self.name!r}: adapt and adapt_statistic go together")


def check_batch(name, arrays, names, scalars) -> None:
    """Trace-time checks of a surrogate's inputs (no runtime cost): per-sample terms pair up
    one to one (a ``[B]`` ratio against ``[B, 1]`` advantages would broadcast to ``[B, B]``)
    and coefficients are scalars."""
    chex.assert_equal_shape(
        list(arrays), custom_message=f"{name}: {', '.join(names)} must have the same shape"
    )
    chex.assert_type(list(arrays), float, custom_message=f"{name}: per-sample terms are floats")
    for label, value in scalars.items():
        chex.assert_rank(value, 0, custom_message=f"{name}: {label} must be a scalar")


_REGISTRY: dict[str, Penalty] = {}

#: Read-only live view of the registered penalties, ``name -> Penalty``, in registration order.
PENALTIES: Mapping[str, Penalty] = MappingProxyType(_REGISTRY)


def register_penalty(penalty: Penalty, *, replace: bool = False) -> Penalty:
    """Adds ``penalty`` to the table (``replace=True`` to redefine an existing name)."""
    if not isinstance(penalty, Penalty):
        raise ValueError(f"expected a Penalty, got {type(penalty).__name__}")
    if penalty.name in _REGISTRY and not replace:
        raise ValueError(f"penalty {penalty.name!r} is already registered; pass replace=True")
    _REGISTRY[penalty.name] = penalty
    return penalty


def unregister_penalty(name: str) -> None:
    """Removes a registered penalty (for tests and interactive experiments)."""
    get_penalty(name)
    del _REGISTRY[name]


def get_penalty(name: str) -> Penalty:
    """The registered :class:`Penalty` called ``name``, or the switched penalty of a
    ``"+"``-joined name of registered ones (:mod:`cimppo_jax.penalties.switch`);
    ``ValueError`` lists the valid names."""
    from cimppo_jax.penalties import switch  # imports this module: loaded on first use

    if switch.is_switched(name):
        members = switch.members_of(name)
        for m in members:
            if m not in _REGISTRY:
                raise ValueError(
                    f"invalid penalty {m!r} in {name!r}; valid choices are {list(_REGISTRY)}"
                )
        return switch.switch_penalty(name, tuple(_REGISTRY[m] for m in members))
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"invalid penalty {name!r}; valid choices are {list(_REGISTRY)}") from None
