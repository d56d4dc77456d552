"""Configs to plain JSON and back, generic over nested dataclasses; field introspection.

A run records the config it ran with (every field, resolved), not the flags it was asked
with, so that it can be rebuilt exactly::

    d = config_to_dict(config)                    # nested dicts of JSON values
    config == config_from_dict(TrainConfig, d)    # True

Both work for any (frozen or ``flax.struct``) dataclass: a nested config is recognised by
its field's default value or ``default_factory``, so a new nested config class needs no
registry. JSON has no tuples: lists come back as tuples (config fields are hashable
sequences), ``None`` and bools as themselves. Construction runs the class's
``__post_init__``, so a record that no longer validates is an error, not a silent default.

:func:`traced_fields` and :func:`field_docs` read a class's traced numbers (the pytree
leaves: fields whose metadata does not say ``pytree_node=False``) and its docstring's
``Attributes:`` lines, which the sweep turns into flags.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Mapping

import numpy as np

__all__ = ["config_from_dict", "config_to_dict", "dict_diff", "field_docs", "traced_fields"]


def _is_config_class(cls) -> bool:
    return isinstance(cls, type) and dataclasses.is_dataclass(cls)


def _is_config(obj) -> bool:
    return dataclasses.is_dataclass(obj) and not isinstance(obj, type)


def _plain(value, path: str):
    if _is_config(value):
        return config_to_dict(value, _path=path)
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, (tuple, list)):
        return [_plain(v, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{path}.{k}") for k, v in value.items()}
    if hasattr(value, "shape") and hasattr(value, "dtype"):  # NumPy or JAX arrays
        a = np.asarray(value)
        if a.ndim == 0:
            return _plain(a.item(), path)
        raise ValueError(
            f"{path} holds an array of shape {a.shape}; only concrete scalar configs can be "
            "recorded (not a stacked config of a vmapped sweep)"
        )
    raise ValueError(f"{path} holds a {type(value).__name__}, which has no JSON form")


def config_to_dict(config, *, _path: str | None = None) -> dict:
    """``{field: value}`` of a dataclass config, nested configs as nested dicts.

    Every init field is recorded, except an ``internal`` one at its default (a field set
    by code only where it is used), so that a record made before such a field existed
    still compares equal; values are JSON types (tuples become lists,
    NumPy and 0-d JAX scalars become Python numbers). Raises ``ValueError`` for a value
    with no JSON form (e.g. a batched array).
    """
    if not _is_config(config):
        raise ValueError(f"config_to_dict needs a dataclass instance, got {type(config).__name__}")
    path = _path or type(config).__name__
    return {
        f.name: _plain(getattr(config, f.name), f"{path}.{f.name}")
        for f in dataclasses.fields(config)
        if f.init and not (f.metadata.get("internal") and _is_default(config, f))
    }


def _is_default(config, field: dataclasses.Field) -> bool:
    value = getattr(config, field.name)
    return isinstance(value, (int, float)) and value == field.default


def _nested_class(field: dataclasses.Field):
    """The config class of a field, from its default value or ``default_factory``."""
    if field.default is not dataclasses.MISSING and _is_config(field.default):
        return type(field.default)
    factory = field.default_factory
    if factory is dataclasses.MISSING:
        return None
    if _is_config_class(factory):
        return factory
    made = factory()  # a factory function, e.g. ``lambda: PPOConfig(num_epochs=10)``
    return type(made) if _is_config(made) else None


def _tuples(value):
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value


def config_from_dict(cls, data: Mapping, *, _path: str | None = None):
    """The ``cls`` config that ``data`` (from :func:`config_to_dict`) describes.

    Fields missing from ``data`` take their defaults; an unknown field is a ``ValueError``
    naming it and the valid fields. Nested dicts become the nested config classes of
    their fields (found from the fields' defaults); lists become tuples.
    """
    if not _is_config_class(cls):
        raise ValueError(f"config_from_dict needs a dataclass class, got {cls!r}")
    path = _path or cls.__name__
    if not isinstance(data, Mapping):
        raise ValueError(f"{path} must be a dict of fields, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"unknown fields {unknown} in {path}; valid fields are {list(fields)}")
    kwargs = {}
    for name, value in data.items():
        nested = _nested_class(fields[name])
        if nested is not None and isinstance(value, Mapping):
            kwargs[name] = config_from_dict(nested, value, _path=f"{path}.{name}")
        else:
            kwargs[name] = _tuples(value)
    return cls(**kwargs)


def dict_diff(was: Mapping, now: Mapping, prefix: str = "") -> list[tuple[str, object, object]]:
    """``[(dotted.path, was, now)]`` of the leaves that differ between two nested dicts."""
    out = []
    for key in sorted(was.keys() | now.keys(), key=str):
        a, b = was.get(key), now.get(key)
        path = f"{prefix}{key}"
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out.extend(dict_diff(a, b, path + "."))
        elif a != b:
            out.append((path, a, b))
    return out


def traced_fields(cls) -> list[str]:
    """The names of ``cls``'s traced number fields (pytree leaves), in field order.

    A field is traced unless its metadata says ``pytree_node=False`` (``flax.struct``'s
    static fields); only fields whose default is a number count (not a nested config), and
    not those marked ``internal`` (set by code, never a flag or a grid axis).
    """
    out = []
    for f in dataclasses.fields(cls):
        if not f.metadata.get("pytree_node", True) or f.metadata.get("internal"):
            continue
        default = f.default
        if isinstance(default, numbers.Real) and not isinstance(default, bool):
            out.append(f.name)
    return out


def field_docs(cls) -> dict[str, str]:
    """``{field: text}`` from the ``Attributes:`` section of ``cls``'s docstring.

    An entry is ``name: text`` or ``name1, name2: text`` (one text for several fields),
    continued on more deeply indented lines; an entry's lines are joined into one.
    """
    lines = (cls.__doc__ or "").expandtabs().splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Attributes:")
    except StopIteration:
        return {}
    entries, indent = [], None
    for line in lines[start + 1 :]:
        if not line.strip():
            continue
        depth = len(line) - len(line.lstrip())
        indent = depth if indent is None else indent
        if depth < indent:  # the section ended
            break
        if depth == indent:
            entries.append(line.strip())
        else:
            entries[-1] += " " + line.strip()
    docs = {}
    for entry in entries:
        head, sep, text = entry.partition(": ")
        if sep:
            for name in head.split(","):
                docs[name.strip()] = text.strip()
    return docs
