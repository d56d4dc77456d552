"""Statistics of paired repeats: medians, pair-by-pair ratios, comparisons, penalty cost."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence


def median(xs: Sequence[float]) -> float:
    """The median of a non-empty sequence, as a float."""
    if not xs:
        raise ValueError("median of an empty sequence")
    return float(statistics.median(xs))


def finite_positive(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def pair_ratios(a: Sequence[float], b: Sequence[float]) -> list[float]:
    """``a[i] / b[i]`` for paired repeats (measured next to each other)."""
    if len(a) != len(b) or not a:
        raise ValueError(f"need two equal, non-empty lists of repeats, got {len(a)} and {len(b)}")
    return [float(x) / float(y) for x, y in zip(a, b, strict=True)]


def compare(
    a: Sequence[float],
    b: Sequence[float],
    *,
    b_name: str,
    ratio_key: str,
    target: float | None = None,
    target_text: str | None = None,
    cpu: tuple[Sequence[float], Sequence[float]] | None = None,
) -> dict:
    """A comparison of two paired series of steps/s.

    Holds both medians, the median of the pair-by-pair ratios ``a[i] / b[i]`` under
    ``ratio_key`` (which is not the ratio of the medians: each pair shares the machine's
    state of that moment), the pairs themselves and, with ``target``, whether the median
    ratio reaches it. ``cpu``, the two series in steps per CPU-second, adds their paired
    ratio as ``cpu_ratio``.
    """
    pairs = pair_ratios(a, b)
    out = {
        "steps_per_s": median(a),
        f"{b_name}_steps_per_s": median(b),
        ratio_key: median(pairs),
        "pair_ratios": pairs,
        "repeats": len(pairs),
    }
    if cpu is not None:
        out["cpu_ratio"] = median(pair_ratios(*cpu))
    if target is not None:
        out["target"] = target_text or f"{ratio_key} >= {target:g}"
        out["target_value"] = target
        if cpu is not None:
            out["met_cpu_time"] = bool(out["cpu_ratio"] >= target)
        out["met"] = bool(out[ratio_key] >= target)
    return out


def penalty_cost(
    penalty_sps: Sequence[float], clip_sps: Sequence[float], limit=0.10, cpu=None
) -> dict:
    """Time cost of a penalty over clip: ``median(clip_sps[i] / penalty_sps[i]) - 1``."""
    out = compare(penalty_sps, clip_sps, b_name="clip", ratio_key="ratio_vs_clip", cpu=cpu)
    cost = median([c / p for c, p in zip(clip_sps, penalty_sps, strict=True)]) - 1.0
    out["cost_over_clip"] = cost
    if cpu is not None:
        out["cpu_cost_over_clip"] = median([c / p for p, c in zip(*cpu, strict=True)]) - 1.0
    out["target"] = f"cost_over_clip <= {limit:.0%}"
    out["target_value"] = limit
    out["met"] = bool(cost <= limit)
    if cpu is not None:
        out["met_cpu_time"] = bool(out["cpu_cost_over_clip"] <= limit)
    return out


def target_row(name: str, comparison: dict, key: str) -> dict:
    """A row of the targets table from a :func:`compare` / :func:`penalty_cost` result."""
    cpu_key = "cpu_cost_over_clip" if key == "cost_over_clip" else "cpu_ratio"
    return {
        "target": name,
        "value": comparison[key],
        "value_cpu_time": comparison.get(cpu_key),
        "met": comparison["met"],
        "met_cpu_time": comparison.get("met_cpu_time"),
    }
