"""Run labels: one name per penalty, as runs, plots, ``--penalty`` and the comparison call it.

A label is a registered penalty (the objective it runs, :mod:`cimppo_jax.penalties.registry`)
with :class:`~cimppo_jax.PenaltyConfig` defaults of its own. Every registered penalty is a
label of its own name with no defaults; a module adds labels with defaults through
:func:`register_label` (CIM's named forms: ``cim_paper``, ``cim_authors``, ...,
:mod:`cimppo_jax.penalties.cim`). The sweep's ``--penalty``, its run ids and ``penalty``
column, the equal-budget comparison's entries (``experiments.fair``) and the plots all read
:func:`labels`; nothing else maps a name to a configuration.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from cimppo_jax.penalties.registry import PENALTIES
from cimppo_jax.validation import check_choice


@dataclasses.dataclass(frozen=True)
class Label:
    """One name a run can have.

    Attributes:
      name: the runs' name (their ``penalty`` column, run ids, plot legends, ``--penalty``).
      penalty: the registered penalty whose objective it runs.
      fields: the ``PenaltyConfig`` fields it sets; the others keep the config's defaults. A
        ``kernel`` here is fixed; without one the task's kernel is used.
      variant: its :func:`~cimppo_jax.cim_variant` name (the sweep's ``--cim-variant``), or
        ``None``.
      per_kernel: a sweep runs it once per ``--kernel`` (a CIM form) rather than once.
      entry: an entry of the equal-budget comparison (``experiments.fair``); ``None``: the
        rule of :func:`labels`.
      title: its legend in plots (default: the name).
    """

    name: str
    penalty: str
    fields: Mapping[str, Any] = dataclasses.field(default_factory=lambda: MappingProxyType({}))
    variant: str | None = None
    per_kernel: bool = False
    entry: bool | None = None
    title: str = ""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"label name must be an identifier, got {self.name!r}")
        object.__setattr__(self, "fields", MappingProxyType(dict(self.fields)))

    @property
    def tuning(self) -> tuple[str, tuple[float, ...]] | None:
        """The coefficient an equal-budget comparison tunes and its grid: its penalty's
        (``None`` while its penalty is not registered)."""
        penalty = PENALTIES.get(self.penalty)
        return None if penalty is None else penalty.tuning

    def config(self, kernel: str = "gaussian", **overrides):
        """Its :class:`~cimppo_jax.PenaltyConfig`: ``kernel`` where the label fixes none,
        ``overrides`` (e.g. ``alpha=0.1``) on top, as explicit flags are."""
        from cimppo_jax.penalties.config import PenaltyConfig  # flax loads with a config only

        fields = {"penalty": self.penalty, "kernel": kernel, **self.fields, **overrides}
        return PenaltyConfig(**fields)


# name -> (label, the penalty registered last when it was added: the label follows it).
_LABELS: dict[str, tuple[Label, str | None]] = {}


def register_label(label: Label, *, replace: bool = False) -> Label:
    """Adds ``label`` to the table (``replace=True`` to redefine one). A label named as a
    registered penalty replaces that penalty's own label; the others follow, in
    :func:`labels`, the penalty registered last before them."""
    if not isinstance(label, Label):
        raise ValueError(f"expected a Label, got {type(label).__name__}")
    if label.name in _LABELS and not replace:
        raise ValueError(f"label {label.name!r} is already registered; pass replace=True")
    _LABELS[label.name] = (label, next(reversed(PENALTIES), None))
    return label


def unregister_label(name: str) -> None:
    """Removes a label added by :func:`register_label` (for tests)."""
    check_choice("label", name, tuple(_LABELS))
    del _LABELS[name]


def labels() -> dict[str, Label]:
    """Every label, ``name -> Label``: each registered penalty's (in registration order),
    each followed by the labels added after it.

    ``entry`` is resolved here: a penalty's own label (named as it) that does not say is an
    entry when the penalty has a ``tuning`` and no other label of that penalty is an entry in
    its place (so ``cim_authors`` stands for ``cim_quadratic`` and ``cim_paper`` for
    ``cim``); any other label is an entry only where it says so.
    """
    raw: dict[str, Label] = {}
    for pen in PENALTIES:
        own = _LABELS.get(pen, (Label(pen, pen), None))[0]
        raw[pen] = own
        for name, (label, after) in _LABELS.items():
            if after == pen and name not in PENALTIES:
                raw[name] = label
    for name, (label, _) in _LABELS.items():
        raw.setdefault(name, label)  # added before any penalty, or after an unregistered one
    stands_in = {lb.penalty for lb in raw.values() if lb.entry and lb.name != lb.penalty}
    out = {}
    for name, lb in raw.items():
        if lb.entry is None:
            own = lb.name == lb.penalty
            entry = own and lb.tuning is not None and lb.penalty not in stands_in
            lb = dataclasses.replace(lb, entry=entry)
        out[name] = lb
    return out


def get_label(name: str) -> Label:
    """The :class:`Label` called ``name``; ``ValueError`` lists the valid names."""
    table = labels()
    check_choice("penalty", name, tuple(table))
    return table[name]


def named_penalty(name: str, kernel: str = "gaussian", **overrides):
    """The :class:`~cimppo_jax.PenaltyConfig` of label ``name`` (``kernel``: the task's, used
    where the label fixes none; ``overrides`` replace its fields)."""
    return get_label(name).config(kernel, **overrides)


def label_of_variant(variant: str) -> str:
    """The label of CIM variant ``variant`` (``"squared"`` -> ``"cim"``, ``"authors"`` ->
    ``"cim_authors"``)."""
    table = labels()
    names = {lb.variant: n for n, lb in table.items() if lb.variant is not None}
    check_choice("cim variant", variant, tuple(names))
    return names[variant]
