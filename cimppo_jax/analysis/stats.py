"""Statistics over seeds: t confidence intervals, bootstrap CIs, the penalty comparison."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as st

#: The paper's claim (Section V, Fig. 5): CIM-PPO >= Clip-PPO > KL-PPO.
PAPER_ORDER = ("cim", "clip", "kl")


def mean_ci95(values):
    """``(mean, half_width)`` of a Student-t 95% confidence interval of the mean.

    NaNs are ignored; with fewer than two values the half-width is NaN.
    """
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    if v.size < 2:
        return float(v.mean()), float("nan")
    half = st.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size)
    return float(v.mean()), float(half)


def bootstrap_ci(values, num_resamples=10_000, seed=0, level=0.95):
    """Percentile bootstrap CI of the mean: ``(low, high)`` (NaN with < 2 values)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = rng.choice(v, size=(num_resamples, v.size), replace=True).mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def bootstrap_diff_ci(a, b, num_resamples=10_000, seed=0, level=0.95):
    """Percentile bootstrap CI of ``mean(a) - mean(b)`` (independent samples)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size < 2 or b.size < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    da = rng.choice(a, size=(num_resamples, a.size)).mean(axis=1)
    db = rng.choice(b, size=(num_resamples, b.size)).mean(axis=1)
    lo, hi = np.quantile(da - db, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def compare_penalties(final_returns: dict) -> dict:
    """Compares the penalties of one task by their per-seed final returns.

    Args:
      final_returns: ``{penalty: [return per seed]}``.

    Returns a dict with, per penalty, the mean and 95% bootstrap CI; for each pair the
    bootstrap CI of the difference of means; and whether the paper's ordering
    ``CIM >= Clip > KL`` holds for the means (``ordering_holds_means``) and is supported
    with confidence (``ordering_significant``: ``Clip > KL`` with the difference's CI above
    0, and ``CIM >= Clip`` not contradicted, i.e. the CI of ``CIM - Clip`` not below 0).
    ``None`` where a penalty of the ordering was not run.
    """
    out = {"penalties": {}, "differences": {}}
    for pen, vals in final_returns.items():
        lo, hi = bootstrap_ci(vals)
        out["penalties"][pen] = {
            "mean": float(np.nanmean(vals)) if len(vals) else float("nan"),
            "bootstrap_ci95": [lo, hi],
            "seeds": int(np.isfinite(np.asarray(vals, float)).sum()),
        }
    pens = list(final_returns)
    for i, p in enumerate(pens):
        for q in pens[i + 1 :]:
            out["differences"][f"{p}-{q}"] = list(
                bootstrap_diff_ci(final_returns[p], final_returns[q])
            )
    if all(p in final_returns for p in PAPER_ORDER):
        m = {p: out["penalties"][p]["mean"] for p in PAPER_ORDER}
        out["ordering_holds_means"] = bool(m["cim"] >= m["clip"] > m["kl"])
        cim_clip = bootstrap_diff_ci(final_returns["cim"], final_returns["clip"])
        clip_kl = bootstrap_diff_ci(final_returns["clip"], final_returns["kl"])
        out["ordering_significant"] = bool(cim_clip[1] >= 0 and clip_kl[0] > 0)
        out["ranking"] = sorted(m, key=lambda p: -m[p])
    else:
        out["ordering_holds_means"] = None
        out["ordering_significant"] = None
        out["ranking"] = sorted(out["penalties"], key=lambda p: -out["penalties"][p]["mean"])
    return out


def describe_comparison(env: str, comparison: dict) -> str:
    """One sentence saying what the comparison shows."""
    means = {p: v["mean"] for p, v in comparison["penalties"].items()}
    ranking = comparison["ranking"][0]
    for prev, p in zip(comparison["ranking"], comparison["ranking"][1:], strict=False):
        ranking += (" = " if np.isclose(means[prev], means[p]) else " > ") + p
    holds = comparison.get("ordering_holds_means")
    if holds is None:
        return f"{env}: ranking by mean final return {ranking} (not all three penalties ran)."
    sig = comparison["ordering_significant"]
    verdict = (
        "holds, with the bootstrap CIs supporting it"
        if holds and sig
        else "holds for the means, but the CIs do not separate the penalties"
        if holds
        else "does NOT hold"
    )
    return f"{env}: ranking by mean final return {ranking}; the paper's CIM >= Clip > KL {verdict}."
