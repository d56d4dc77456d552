"""Statistics over seeds: t intervals, paired or Welch differences, the penalty comparison.

Why t intervals and not the bootstrap. An RL comparison has few seeds (5 in the paper's
protocol). At n = 5 the percentile bootstrap of a mean covers the true mean about 85% of the
time instead of 95%: its resampled means have the spread of ``s * sqrt((n-1)/n) / sqrt(n)``
(the plug-in standard deviation) and normal quantiles (1.96) where the exact interval has
``s / sqrt(n)`` and t quantiles (2.78 at 4 degrees of freedom). Its width is about 0.6 of the
t interval. The Student-t interval (a mean), the paired t interval (a difference over the
same seeds) and the Welch-t interval (a difference over different seeds, unequal variances)
are exact for normal returns and keep close to 95% for moderately skewed ones.
``tests/test_analysis_stats.py`` simulates the coverage of all of them at n = 5; BCa, the
other candidate, is a bootstrap too and undercovers at n = 5 for the same reason.

A difference is *decided* when its interval excludes 0 (its raw decision: ``decided``). Two
penalties whose seeds all reach the task's maximum (within a small tolerance) tie there; the
tie decides nothing about which is better, so it is *not decided* either, whatever the
interval (zero-width when every return is the maximum), and it is no test of a family.

A report's claims go through :func:`holm_decisions`: the family is every test the report
makes (each comparison's two-sided difference test and, given a margin, its equivalence
test, :func:`equivalence`: two one-sided t tests, TOST), Holm-adjusted together at
:data:`ALPHA`, so that the chance of any false claim of the report, "differs" or
"equivalent", stays under 5%. A comparison's ``outcome`` is then ``"decided"`` (the
difference, after Holm), ``"equivalent"`` (inside the margin, after Holm) or ``"not
decided"``. Words like "equal", "keeps up" or "matches" are for ``"equivalent"`` only.
Holm is the ten lines of :func:`holm` (scipy has Benjamini-Hochberg,
``scipy.stats.false_discovery_control``, not Holm; no dependency for it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from scipy import stats as st

#: The paper's claim (Section V, Fig. 5): CIM-PPO >= Clip-PPO > KL-PPO.
PAPER_ORDER = ("cim", "clip", "kl")

#: A tie at the task's maximum: every seed within this fraction of the task's score range
#: (max - random) of the maximum (5 on inverted_pendulum's 0..1000).
TIE_TOLERANCE = 0.005

#: The family-wise error rate of a report's Holm-adjusted claims, and each test's level.
ALPHA = 0.05

PAIRED = "paired t"
WELCH = "Welch t"


def _finite(values):
    v = np.asarray(values, float).ravel()
    return v[np.isfinite(v)]


def mean_ci95(values):
    """``(mean, half_width)`` of a Student-t 95% confidence interval of the mean.

    NaNs are ignored; with fewer than two values the half-width is NaN.
    """
    v = _finite(values)
    if v.size == 0:
        return float("nan"), float("nan")
    if v.size < 2:
        return float(v.mean()), float("nan")
    half = st.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size)
    return float(v.mean()), float(half)


def t_interval(values, level=0.95):
    """Student-t interval of the mean: ``(low, high)``, NaN with fewer than 2 values.

    ``mean +- t(1 - (1 - level) / 2, n - 1) * s / sqrt(n)``.
    """
    v = _finite(values)
    if v.size < 2:
        return float("nan"), float("nan")
    half = st.t.ppf(1 - (1 - level) / 2, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size)
    return float(v.mean() - half), float(v.mean() + half)


def welch_interval(a, b, level=0.95):
    """Welch-t interval of ``mean(a) - mean(b)`` for independent samples: ``(low, high)``.

    ``se = sqrt(s_a^2 / n_a + s_b^2 / n_b)`` with the Welch-Satterthwaite degrees of freedom
    ``se^4 / ((s_a^2/n_a)^2 / (n_a - 1) + (s_b^2/n_b)^2 / (n_b - 1))``. Zero spread in both
    gives the zero-width interval at the difference. NaN with fewer than 2 values in either.
    """
    a, b = _finite(a), _finite(b)
    if a.size < 2 or b.size < 2:
        return float("nan"), float("nan")
    d = a.mean() - b.mean()
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se == 0:
        return float(d), float(d)
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    half = st.t.ppf(1 - (1 - level) / 2, df) * se
    return float(d - half), float(d + half)


def paired_interval(a, b, level=0.95):
    """Paired-t interval of ``mean(a - b)``, ``a[i]`` and ``b[i]`` from the same seed.

    The Student-t interval of the per-seed differences (pairs with a NaN are dropped).
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need equal lengths, got {a.size} and {b.size}")
    return t_interval(a - b, level)


def bootstrap_ci(values, num_resamples=10_000, seed=0, level=0.95):
    """Percentile bootstrap CI of the mean: ``(low, high)`` (NaN with < 2 values).

    Kept for comparison only: at 5 seeds it covers about 85% instead of ``level`` (see the
    module's docstring); the comparisons use :func:`t_interval`.
    """
    v = _finite(values)
    if v.size < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = rng.choice(v, size=(num_resamples, v.size), replace=True).mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def bootstrap_diff_ci(a, b, num_resamples=10_000, seed=0, level=0.95):
    """Percentile bootstrap CI of ``mean(a) - mean(b)`` (independent samples).

    Kept for comparison only: it undercovers at few seeds (about 88% at 5 and 5); the
    comparisons use :func:`welch_interval` or :func:`paired_interval`.
    """
    a, b = _finite(a), _finite(b)
    if a.size < 2 or b.size < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    da = rng.choice(a, size=(num_resamples, a.size)).mean(axis=1)
    db = rng.choice(b, size=(num_resamples, b.size)).mean(axis=1)
    lo, hi = np.quantile(da - db, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def _by_seed(values):
    # {seed: value} with finite values only, or None for a bare sequence (seeds unknown).
    if isinstance(values, Mapping):
        return {int(s): float(v) for s, v in values.items() if np.isfinite(float(v))}
    return None


def _values(values):
    if isinstance(values, Mapping):
        return np.asarray([float(v) for v in values.values()], float)
    return np.asarray(values, float)


def difference(a, b, level=0.95, task_max=None, tie_tol=0.0, margin=None, with_p=False) -> dict:
    """The difference ``mean(a) - mean(b)`` with its interval and whether it is decided.

    Args:
      a, b: per-seed returns, each a sequence or a ``{seed: return}`` mapping. When both are
        mappings with the same seeds (finite values), the seeds are paired (paired t);
        otherwise the samples are taken as independent (Welch t).
      task_max: the task's maximum return, if known; with ``tie_tol``, the tie at it.
      margin: the equivalence margin; given, the result has the raw two-sided ``p`` and
        ``equivalence`` (:func:`equivalence`), the tests :func:`holm_decisions` adjusts
        (``p`` ``None`` where nothing is tested: a tie at the maximum, under 2 seeds).
      with_p: the raw ``p`` without a margin (a task with none: no equivalence tested).

    Returns ``{"estimate", "ci95": [low, high], "method", "seeds", "decided", "direction",
    "reason"}``; ``direction`` is ``"a > b"`` or ``"b > a"`` (names filled in by the
    caller) when decided, else ``None``.
    """
    sa, sb = _by_seed(a), _by_seed(b)
    paired = sa is not None and sb is not None and len(sa) >= 2 and sa.keys() == sb.keys()
    if paired:
        seeds = sorted(sa)
        va, vb = np.array([sa[s] for s in seeds]), np.array([sb[s] for s in seeds])
        lo, hi = paired_interval(va, vb, level)
        n = len(seeds)
    else:
        va, vb = _finite(_values(a)), _finite(_values(b))
        lo, hi = welch_interval(va, vb, level)
        n = [int(va.size), int(vb.size)]
    est = float(va.mean() - vb.mean()) if va.size and vb.size else float("nan")
    tie = (
        task_max is not None
        and va.size > 0
        and vb.size > 0
        and bool(np.all(np.abs(np.concatenate([va, vb]) - task_max) <= tie_tol))
    )
    if tie:
        decided, reason = False, "tie at the task's maximum"
    elif not np.isfinite(lo):
        decided, reason = False, "fewer than 2 seeds"
    elif lo > 0 or hi < 0:
        decided, reason = True, "interval excludes 0"
    else:
        decided, reason = False, "interval contains 0"
    direction = None if not decided else ("a > b" if lo > 0 else "b > a")
    out = {
        "estimate": est,
        "ci95": [lo, hi],
        "method": PAIRED if paired else WELCH,
        "seeds": n,
        "decided": decided,
        "direction": direction,
        "reason": reason,
    }
    if margin is not None or with_p:
        tested = not tie and np.isfinite(lo)
        out["p"] = _p(va, vb, paired, 0.0, "two-sided") if tested else None
    if margin is not None:
        out["equivalence"] = (
            equivalence(va, vb, margin, paired)
            if tested
            else {"margin": float(margin), "ci90": [None, None], "p": None}
        )
    return out


def _p(va, vb, paired, delta, alternative) -> float:
    """The t test's p of ``mean(a) - mean(b)`` against ``delta`` (paired: the one-sample t
    of the differences; else Welch). With no spread the data decide exactly: 0 or 1."""
    d = float(va.mean() - vb.mean())
    spread = np.std(va - vb) if paired else np.std(va) + np.std(vb)
    if spread == 0:
        hit = {"two-sided": d != delta, "greater": d > delta, "less": d < delta}[alternative]
        return 0.0 if hit else 1.0
    if paired:
        return float(st.ttest_1samp(va - vb, delta, alternative=alternative).pvalue)
    return float(st.ttest_ind(va - delta, vb, equal_var=False, alternative=alternative).pvalue)


def equivalence(a, b, margin, paired=True, alpha=ALPHA) -> dict:
    """The equivalence test (TOST) of ``mean(a) - mean(b)`` at ``margin``.

    Two one-sided t tests, paired by seed (or Welch): ``H0: diff <= -margin`` against
    ``diff > -margin``, and ``H0: diff >= margin`` against ``diff < margin``; ``p`` is the
    larger of their p values. ``p < alpha`` is the same as the ``1 - 2 alpha`` interval
    (``ci90``) lying inside ``(-margin, margin)``. Returns ``{"margin", "ci90", "p"}``.
    """
    va, vb = _finite(a), _finite(b)
    if paired:
        lo, hi = paired_interval(va, vb, 1 - 2 * alpha)
    else:
        lo, hi = welch_interval(va, vb, 1 - 2 * alpha)
    lower = _p(va, vb, paired, -float(margin), "greater")
    upper = _p(va, vb, paired, float(margin), "less")
    return {"margin": float(margin), "ci90": [lo, hi], "p": max(lower, upper)}


def holm(pvalues) -> list[float]:
    """Holm's step-down adjusted p values, in the order given.

    Sorted ascending, the ``i``-th (from 0) of ``m`` becomes ``min(1, (m - i) p_(i))``, made
    non-decreasing along the order; a hypothesis is rejected at family-wise level ``alpha``
    when its adjusted p is below ``alpha`` (Holm, 1979).
    """
    p = np.asarray(pvalues, float)
    adjusted, running = np.empty(p.size), 0.0
    for rank, i in enumerate(np.argsort(p, kind="stable")):
        running = max(running, min(1.0, (p.size - rank) * p[i]))
        adjusted[i] = running
    return [float(x) for x in adjusted]


def holm_decisions(tests, alpha=ALPHA) -> int:
    """Holm-adjusts a family of :func:`difference` results together (in place).

    Each test's ``p`` and, where present, its ``equivalence["p"]`` (``None``: not tested)
    are the family's hypotheses. Adds ``p_holm`` and ``decided_holm`` to each test,
    ``p_holm`` and ``equivalent`` to its ``equivalence``, and ``outcome``: ``"decided"``
    (the difference, after Holm; ``direction`` says which way), ``"equivalent"`` (inside
    the margin, after Holm) or ``"not decided"``. Returns the family's size.
    """
    tests = list(tests)
    members = [(t, "p") for t in tests if t.get("p") is not None]
    members += [
        (t["equivalence"], "p") for t in tests if (t.get("equivalence") or {}).get("p") is not None
    ]
    for (holder, key), adj in zip(members, holm([h[key] for h, key in members]), strict=True):
        holder[f"{key}_holm"] = adj
    for t in tests:
        t.setdefault("p_holm", None)
        t["decided_holm"] = t["p_holm"] is not None and t["p_holm"] < alpha
        eq = t.get("equivalence")
        if eq is not None:
            eq.setdefault("p_holm", None)
            eq["equivalent"] = eq["p_holm"] is not None and eq["p_holm"] < alpha
        if t["decided_holm"]:
            t["outcome"] = "decided"
        elif eq is not None and eq["equivalent"]:
            t["outcome"] = "equivalent"
        else:
            t["outcome"] = "not decided"
    return len(members)


def _tie_bounds(bounds):
    if bounds is None:
        return None, 0.0
    random, top = bounds
    return float(top), TIE_TOLERANCE * abs(float(top) - float(random))


def compare_penalties(final_returns: dict, bounds=None, margin=None) -> dict:
    """Compares the penalties of one task by their per-seed final returns.

    Args:
      final_returns: ``{penalty: per-seed returns}``, each a sequence or a
        ``{seed: return}`` mapping (mappings of the same seeds are compared paired).
      bounds: the task's ``(random, max)`` scores, if known: returns of both penalties all
        within :data:`TIE_TOLERANCE` of the range of the max tie there (not decided).
      margin: the task's equivalence margin, if any: each pair is also tested for
        equivalence (:func:`equivalence`).

    Returns a dict with:

    - ``penalties``: per penalty its ``mean``, Student-t ``ci95`` ``[low, high]``,
      ``seeds`` (the count), ``seed_ids`` (``None`` for a bare sequence), ``values``;
    - ``tests``: per pair ``"p-q"`` (in the given order) :func:`difference`'s dict with
      ``direction`` named (``"p > q"``) and ``differences``: its ``ci95`` alone. The
      pairs are one family (:func:`holm_comparisons`): ``decided`` is the decision after
      Holm, ``decided_raw`` the interval's alone, ``outcome`` ``"decided"``,
      ``"equivalent"`` or ``"not decided"``;
    - ``verdict`` on the paper's ``CIM >= Clip > KL``: ``"holds"`` (``Clip > KL`` decided,
      and ``CIM >= Clip`` not contradicted: ``Clip > CIM`` not decided), ``"does not
      hold"`` (``KL > Clip`` or ``Clip > CIM`` decided), else ``"not decided"``; ``None``
      where a penalty of the claim was not run. ``ordering_significant`` is
      ``verdict == "holds"``; ``ordering_holds_means`` the claim for the means alone.
    - ``ranking``: the penalties by mean, best first.
    """
    task_max, tol = _tie_bounds(bounds)
    out = {"penalties": {}, "tests": {}, "differences": {}}
    for pen, vals in final_returns.items():
        seeds = _by_seed(vals)
        v = _values(vals)
        fin = _finite(v)
        lo, hi = t_interval(fin)
        out["penalties"][pen] = {
            "mean": float(fin.mean()) if fin.size else float("nan"),
            "ci95": [lo, hi],
            "ci_method": "Student t",
            "seeds": int(fin.size),
            "seed_ids": None if seeds is None else [int(s) for s in vals],
            "values": [float(x) for x in v],
        }
    pens = list(final_returns)
    for i, p in enumerate(pens):
        for q in pens[i + 1 :]:
            d = difference(
                final_returns[p],
                final_returns[q],
                task_max=task_max,
                tie_tol=tol,
                margin=margin,
                with_p=True,
            )
            d["direction"] = {"a > b": f"{p} > {q}", "b > a": f"{q} > {p}", None: None}[
                d["direction"]
            ]
            out["tests"][f"{p}-{q}"] = d
            out["differences"][f"{p}-{q}"] = d["ci95"]
    means = {p: v["mean"] for p, v in out["penalties"].items()}
    out["ranking"] = sorted(means, key=lambda p: -means[p] if np.isfinite(means[p]) else math.inf)
    out["ordering_holds_means"] = (
        bool(means["cim"] >= means["clip"] > means["kl"])
        if all(p in final_returns for p in PAPER_ORDER)
        else None
    )
    holm_comparisons([out])
    return out


def _verdict(comparison) -> str | None:
    if not all(p in comparison["penalties"] for p in PAPER_ORDER):
        return None
    won = {t["direction"] for t in comparison["tests"].values() if t["decided"]}
    if "kl > clip" in won or "clip > cim" in won:
        return "does not hold"
    return "holds" if "clip > kl" in won else "not decided"


def holm_comparisons(comparisons, alpha=ALPHA) -> int:
    """Holm over every test of several :func:`compare_penalties` results together: one
    report's family (a sweep's tasks and grid points). In place, and again from the raw
    decisions when called again on a larger family.

    Each test keeps its interval's decision as ``decided_raw`` (and ``direction_raw``);
    ``decided`` and ``direction`` become the decision after Holm (:func:`holm_decisions`),
    a raw decision lost to Holm gets the ``reason`` ``"not after Holm (...)"``, and each
    comparison's ``verdict`` is taken again from the adjusted decisions. Returns the
    family's size (also ``family`` in each comparison).
    """
    tests = [t for c in comparisons for t in c["tests"].values()]
    for t in tests:
        t.setdefault("decided_raw", t["decided"])
        t.setdefault("direction_raw", t["direction"])
        t.setdefault("reason_raw", t["reason"])
        t.pop("p_holm", None)
        (t.get("equivalence") or {}).pop("p_holm", None)
    size = holm_decisions(tests, alpha)
    for t in tests:
        t["decided"] = bool(t["decided_raw"] and t["decided_holm"])
        t["direction"] = t["direction_raw"] if t["decided"] else None
        t["reason"] = t["reason_raw"]
        if t["decided_raw"] and not t["decided"]:
            t["reason"] = f"not after Holm (p {t['p']:.2g}, Holm p {t['p_holm']:.2g})"
        if t["decided"]:
            t["outcome"] = "decided"
        elif t["outcome"] == "decided":  # by Holm p alone, not by the interval
            t["outcome"] = "not decided"
    for c in comparisons:
        c["family"] = size
        c["verdict"] = _verdict(c)
        c["ordering_significant"] = None if c["verdict"] is None else c["verdict"] == "holds"
    return size


def describe_comparison(env: str, comparison: dict) -> str:
    """One sentence: the ranking, which pairs are decided (after Holm) or equivalent, and
    how, the verdict on the claim."""
    means = {p: v["mean"] for p, v in comparison["penalties"].items()}
    order = comparison["ranking"]
    ranking = order[0]
    for prev, p in zip(order, order[1:], strict=False):
        ranking += (" = " if np.isclose(means[prev], means[p]) else " > ") + p
    decided, equal, open_ = [], [], []
    for pair, t in comparison["tests"].items():
        if t["decided"]:
            decided.append(f"{t['direction']} ({t['method']})")
        elif t.get("outcome") == "equivalent":
            equal.append(f"{pair.replace('-', ' = ')} (within ±{t['equivalence']['margin']:g})")
        else:
            open_.append(f"{pair.replace('-', ' vs ')} ({t['reason']})")
    family = comparison.get("family")
    held = f", Holm over {family} test{'s' * (family != 1)}" if family else ""
    parts = [f"{env}: ranking by mean final return {ranking}"]
    parts.append(f"decided (95% interval excludes 0{held}): " + ", ".join(decided))
    if not decided:
        parts[-1] = "no pair decided"
    if equal:
        parts.append(f"equivalent (TOST{held}): " + ", ".join(equal))
    if open_:
        parts.append("not decided: " + ", ".join(open_))
    verdict = comparison.get("verdict")
    if verdict is None:
        return "; ".join(parts) + "; the paper's claim is not tested (not all three penalties ran)."
    if verdict == "not decided":
        verdict = "is not decided"
    if verdict == "holds":
        cim_clip = comparison["tests"].get("cim-clip") or comparison["tests"].get("clip-cim")
        verdict += "" if cim_clip["decided"] else " (CIM >= Clip not contradicted)"
    return "; ".join(parts) + f"; the paper's CIM >= Clip > KL {verdict}."
