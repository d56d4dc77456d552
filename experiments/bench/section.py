"""What a benchmark section is: how it measures, how it reports, which targets it judges."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from experiments.bench.settings import Sizes


@dataclasses.dataclass
class Context:
    """What sections share within a run.

    ``cache`` holds compiled programs that several sections time (the fused trainer of a
    setting is compiled once); ``results`` is the run's results so far (limits reads the
    matmul rate measured before it).
    """

    cache: dict = dataclasses.field(default_factory=dict)
    results: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Section:
    """One part of the benchmark.

    Attributes:
      name: its key in ``bench.json`` and its name for ``--sections``.
      measure: ``(sizes, context) -> results`` (JSON-able).
      report: ``(its results, all results) -> blocks`` (see :mod:`experiments.bench.table`);
        a pure function of results, so ``--from-json`` re-renders without measuring.
      targets: ``its results -> rows`` of the targets table (``target``, ``value``, ``met``,
        ``value_cpu_time``, ``met_cpu_time``, optional ``note``).
      part_of: a preliminary measurement that runs when that section is selected.
      shares_programs: ``False`` clears the compiled-program cache before it runs (frees
        memory once no later section can reuse a program).
    """

    name: str
    measure: Callable[[Sizes, Context], dict]
    report: Callable[[dict, dict], list] | None = None
    targets: Callable[[dict], list[dict]] | None = None
    part_of: str | None = None
    shares_programs: bool = True
