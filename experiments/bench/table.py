"""Declarative tables and the one renderer that turns them into Markdown.

A section describes its report as a list of blocks: a ``str`` (a paragraph, printed as is),
a :class:`Heading` or a :class:`Table`. A table is its columns and its rows; a
:class:`Column` says what its header is, how to get its value from a row (a dotted key
path, a function of the row, or a tuple of those for a compound cell such as
``31.1 / 40.0``) and how to format it. Adding a column is one ``Column(...)`` in the
section that owns the table; nothing else reads the section's keys.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

Getter = str | Callable[[Any], Any]


# ------------------------------------------------------------------------------ formats


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def num(spec: str = "", suffix: str = "", scale: float = 1.0) -> Callable[[Any], str]:
    """A format for numbers, ``f"{x * scale:{spec}}{suffix}"``; ``-`` for a missing value."""

    def fmt(x) -> str:
        return f"{x * scale:{spec}}{suffix}" if _number(x) else "-"

    return fmt


def text(x) -> str:
    """Any value as ``str``; ``-`` when missing."""
    return "-" if x is None else str(x)


def choice(mapping: Mapping) -> Callable[[Any], str]:
    """A format that looks the value up in ``mapping`` (e.g. ``{True: "yes", ...}``)."""
    return lambda x: mapping[x]


def rate(x) -> str:
    """``123k`` / ``1.23M`` style for steps/s."""
    if not _number(x):
        return "-"
    if x >= 1e6:
        return f"{x / 1e6:.2f}M"
    if x >= 1e4:
        return f"{x / 1e3:.0f}k"
    if x >= 1e3:
        return f"{x / 1e3:.1f}k"
    return f"{x:.0f}"


def nbytes(x) -> str:
    if not _number(x):
        return "-"
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if x >= size:
            return f"{x / size:.1f} {unit}"
    return f"{x} B"


def flops(x) -> str:
    if not _number(x):
        return "-"
    for unit, size in (("TFLOP/s", 1e12), ("GFLOP/s", 1e9), ("MFLOP/s", 1e6)):
        if x >= size:
            return f"{x / size:.2f} {unit}"
    return f"{x:.0f} FLOP/s"


ratio = num(".2f", "x")  # 1.34x
seconds = num(".1f")  # 31.1
percent = num(".0%")  # 33%


# ------------------------------------------------------------------------------- blocks


def pluck(row, path: str):
    """``row["a"]["b"]`` for ``path="a.b"``; ``None`` where a key is missing."""
    for key in path.split("."):
        if not isinstance(row, Mapping) or key not in row:
            return None
        row = row[key]
    return row


@dataclasses.dataclass(frozen=True)
class Column:
    """One column: its header, how to get a row's value, how to format it.

    ``get`` is a dotted key path into the row, a function of the row, or a tuple of
    those: a compound cell whose parts are formatted one by one and joined by ``template``
    (``"{} ({})"``) or, without one, by ``" / "``. A value that is already a ``str`` is
    printed as is (e.g. ``"(one program)"``); every other value goes through ``fmt``.
    """

    header: str
    get: Getter | tuple[Getter, ...]
    fmt: Callable[[Any], str] = text
    template: str | None = None

    def cell(self, row) -> str:
        parts = self.get if isinstance(self.get, tuple) else None
        value = tuple(_value(g, row) for g in parts) if parts else _value(self.get, row)
        if isinstance(value, tuple):  # a compound cell (or a function returning parts)
            cells = [self._one(v) for v in value]
            return self.template.format(*cells) if self.template else " / ".join(cells)
        return self._one(value)

    def _one(self, value) -> str:
        return value if isinstance(value, str) else self.fmt(value)


def with_cpu(header: str, wall: Getter, cpu: Getter, fmt: Callable[[Any], str] = ratio) -> Column:
    """A column ``wall (CPU time)``: a figure from wall-clock time beside the same from CPU
    time (``header`` names the figure and ends in ``(CPU time)``)."""
    return Column(header, (wall, cpu), fmt, template="{} ({})")


def _value(get: Getter, row):
    return pluck(row, get) if isinstance(get, str) else get(row)


@dataclasses.dataclass(frozen=True)
class Table:
    columns: Sequence[Column]
    rows: Sequence


@dataclasses.dataclass(frozen=True)
class Heading:
    text: str


def labelled(mapping: Mapping[str, Mapping], key: str = "label") -> list[dict]:
    """Rows from ``{label: result}``: each result with its label under ``key``."""
    return [{key: label, **value} for label, value in mapping.items()]


def render(blocks: Sequence) -> list[str]:
    """Markdown lines of ``blocks``, each followed by a blank line."""
    lines = []
    for block in blocks:
        if isinstance(block, Heading):
            lines.append(f"### {block.text}")
        elif isinstance(block, Table):
            lines.append("| " + " | ".join(c.header for c in block.columns) + " |")
            lines.append("|" + "---|" * len(block.columns))
            for row in block.rows:
                lines.append("| " + " | ".join(c.cell(row) for c in block.columns) + " |")
        elif isinstance(block, str):
            lines.append(block)
        else:
            raise ValueError(f"invalid report block {block!r}; valid: str, Heading, Table")
        lines.append("")
    return lines
