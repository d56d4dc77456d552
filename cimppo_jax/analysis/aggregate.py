"""The claim across tasks: IQM of normalised scores and the probability of improvement.

Per task, a final return becomes the normalised score ``(score - random) / (max - random)``
(0 at a random policy, 1 at the task's maximum), with per-task bounds from
:data:`TASK_BOUNDS` or passed in; a task with no entry is normalised by the observed min and
max of its runs (all penalties together), and the result says so. Across tasks, per
penalty:

- the interquartile mean (IQM: the mean of the middle 50% of all runs' scores, pooled over
  tasks) with a 95% stratified-bootstrap interval (runs resampled within each task);
- for each pair, the probability of improvement ``P(X > Y)``: per task the probability that
  a run of X beats a run of Y (ties count half), averaged over tasks, with its
  stratified-bootstrap interval (X and Y resampled independently within each task).

These are the estimators of ``rliable`` (Agarwal et al., 2021); the point estimates call
``rliable.metrics``. The bootstrap is done here, vectorised, because ``rliable.library``
needs the ``arch`` package, which does not import with pandas 3; it resamples the same way
(per task, with replacement; percentile interval). A probability of improvement is
*decided* when its interval excludes 0.5, and only when every task has at least
:data:`MIN_RUNS` runs of both penalties. With fewer, the stratified bootstrap degenerates:
when every run of X beats every run of Y on each task, every resample does too and the
interval collapses to ``[1, 1]``; with 2 runs each, two equal penalties separate that way by
chance with probability 1/3 per task (2 of the 4!/(2!2!) = 6 orderings), so the claim would
call "decided" what the per-task t interval (:func:`cimppo_jax.analysis.stats.difference`,
12.7 standard errors either side at 1 degree of freedom) calls "not decided". At 5 runs each the
chance is 2/252 (under 1%). Below :data:`MIN_RUNS` a pair is "not decided (too few seeds:
n)", ``n`` the smallest run count; 5 is the paper's seed count and the protocol's (the
fresh-seed stage of ``experiments.fair_comparison``). Even at 5 the bootstrap intervals are
optimistic (see :mod:`cimppo_jax.analysis.stats`); they summarise, the per-task t intervals
decide. So the probabilities of improvement are descriptive: they have no exact p value and
join no Holm family (:func:`cimppo_jax.analysis.stats.holm_decisions`); their ``decided``
says only that the interval excludes 0.5, and docs/RESULTS.md does not read it as a decision.
"""

from __future__ import annotations

import math

import numpy as np
from rliable import metrics
from scipy import stats as st

from cimppo_jax.analysis.stats import PAPER_ORDER
from cimppo_jax.tasks import column

#: ``{env: (random score, max score)}`` of the known tasks (:data:`cimppo_jax.tasks.TASKS`).
TASK_BOUNDS = column("bounds")

#: Fewer runs of a penalty on some task than this: its probabilities of improvement are not
#: decided, whatever their bootstrap interval (see the module docstring).
MIN_RUNS = 5

TABLE = "table"
OBSERVED = "observed min/max of the runs (no entry in TASK_BOUNDS)"


def task_bounds(env, scores=(), bounds=None):
    """``(random, max, source)`` of ``env``: from ``bounds`` or :data:`TASK_BOUNDS`, else the
    observed min and max of ``scores`` (all runs of the task)."""
    table = TASK_BOUNDS if bounds is None else bounds
    if env in table:
        lo, hi = table[env]
        return float(lo), float(hi), TABLE
    v = np.asarray(list(scores), float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan"), OBSERVED
    return float(v.min()), float(v.max()), OBSERVED


def normalise(scores, random, top):
    """``(scores - random) / (top - random)``; all 0 when ``top == random`` (one value)."""
    s = np.asarray(scores, float)
    return np.zeros_like(s) if top == random else (s - random) / (top - random)


def _iqm_reps(tasks, rng, reps):
    # tasks: list of 1-D score arrays, one per task; returns [reps] IQMs of the resampled pool.
    pooled = np.concatenate([t[rng.integers(t.size, size=(reps, t.size))] for t in tasks], axis=1)
    return st.trim_mean(pooled, 0.25, axis=1)


def _poi(x, y):
    # P(X > Y) + P(X = Y) / 2 over all pairs of runs; x [..., nx], y [..., ny].
    gt = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    eq = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return gt + 0.5 * eq


def probability_of_improvement(xs, ys):
    """``P(X > Y)`` averaged over tasks; ``xs``, ``ys``: per task, the runs' scores.

    rliable's definition (Mann-Whitney U / (n_x n_y) per task, ties counting half), for run
    counts that may differ between tasks.
    """
    return float(np.mean([_poi(np.asarray(x), np.asarray(y)) for x, y in zip(xs, ys, strict=True)]))


def _interval(reps, level):
    lo, hi = np.quantile(reps, [(1 - level) / 2, 1 - (1 - level) / 2])
    return [float(lo), float(hi)]


def _per_task_scores(summary):
    # {env: {penalty: (kernel, {seed: score})}}, preferring the task comparison's values
    # (taken at the budget every penalty reached) over each cell's own last evaluation.
    out = {}
    for s in summary:
        env, pen = s["env"], s["penalty"]
        comp = (s.get("task_comparison") or {}).get("penalties", {}).get(pen)
        if comp is not None and comp.get("seed_ids") is not None:
            by_seed = dict(zip(comp["seed_ids"], comp["values"], strict=True))
        else:
            by_seed = dict(zip(s["seeds"], s["final_return_per_seed"], strict=True))
        by_seed = {k: float(v) for k, v in by_seed.items() if v is not None and math.isfinite(v)}
        if by_seed:
            out.setdefault(env, {})[pen] = (s["kernel"], by_seed)  # the last kernel listed
    return out


def aggregate_claim(
    summary, bounds=None, reps=2000, level=0.95, seed=0, min_runs=MIN_RUNS
) -> dict | None:
    """The penalties compared across the tasks of a sweep's summary (:func:`summarize`).

    Args:
      summary: the list :func:`cimppo_jax.analysis.results.summarize` returns (or
        ``summary.json`` loaded).
      bounds: ``{env: (random, max)}`` to use instead of :data:`TASK_BOUNDS`.
      reps: bootstrap resamples.
      min_runs: the fewest runs per task and penalty for a decided probability of
        improvement (:data:`MIN_RUNS`); below it a pair is not decided, with ``reason``
        ``"too few seeds: n"``.

    Only tasks where every penalty of the summary has a finite score enter (the others
    are listed in ``tasks_left_out``); ``None`` when no task has two penalties. Returns
    ``{"tasks", "tasks_left_out", "normalisation": {env: {random, max, source}},
    "kernels": {env: {penalty: kernel}}, "seeds": {env: {penalty: n}}, "iqm": {penalty:
    {estimate, ci95}}, "probability_of_improvement": {"p>q": {estimate, ci95, ci_family,
    decided, direction, reason}}, "min_runs", "method", "sentence"}``. A pair is decided
    when ``ci_family``, its interval at the Bonferroni level over the pairs, excludes 0.5.
    """
    if not isinstance(min_runs, int) or min_runs < 2:
        raise ValueError(f"min_runs must be an int >= 2, got {min_runs!r}")
    per_task = _per_task_scores(summary)
    pens = [p for p in PAPER_ORDER if any(p in d for d in per_task.values())]
    pens += sorted({p for d in per_task.values() for p in d} - set(pens))
    tasks, left_out = [], {}
    for env, d in per_task.items():
        missing = [p for p in pens if p not in d]
        if missing:
            left_out[env] = f"no evaluated runs of {missing}"
        else:
            tasks.append(env)
    if len(pens) < 2 or not tasks:
        return None
    norm, scores = {}, {p: [] for p in pens}
    for env in tasks:
        raw = [v for p in pens for v in per_task[env][p][1].values()]
        lo, hi, source = task_bounds(env, raw, bounds)
        norm[env] = {"random": lo, "max": hi, "source": source}
        for p in pens:
            scores[p].append(normalise(list(per_task[env][p][1].values()), lo, hi))
    rng = np.random.default_rng(seed)
    iqm = {}
    for p in pens:
        point = float(metrics.aggregate_iqm(np.concatenate(scores[p])))
        iqm[p] = {"estimate": point, "ci95": _interval(_iqm_reps(scores[p], rng, reps), level)}
    poi = {}
    # Bonferroni over the pairs: a pair is decided when its interval at level
    # 1 - (1 - level) / m excludes 0.5, so the claim's family-wise error stays at 1 - level.
    pairs = len(pens) * (len(pens) - 1) // 2
    family_level = 1 - (1 - level) / pairs
    for i, p in enumerate(pens):
        for q in pens[i + 1 :]:
            point = probability_of_improvement(scores[p], scores[q])
            boot = np.mean(
                [
                    _poi(
                        x[rng.integers(x.size, size=(reps, x.size))],
                        y[rng.integers(y.size, size=(reps, y.size))],
                    )
                    for x, y in zip(scores[p], scores[q], strict=True)
                ],
                axis=0,
            )
            ci = _interval(boot, level)
            wide = _interval(boot, family_level)
            fewest = min(min(x.size, y.size) for x, y in zip(scores[p], scores[q], strict=True))
            held = f" (Bonferroni over {pairs} pairs)" if pairs > 1 else ""
            if fewest < min_runs:  # the bootstrap degenerates: nothing is decided
                decided, reason = False, f"too few seeds: {fewest}"
            elif wide[0] > 0.5 or wide[1] < 0.5:
                decided, reason = True, "interval excludes 0.5" + held
            else:
                decided, reason = False, "interval contains 0.5" + held
            poi[f"{p}>{q}"] = {
                "estimate": point,
                "ci95": ci,
                "decided": decided,
                "ci_family": wide,
                "direction": None
                if not decided
                else (f"{p} > {q}" if wide[0] > 0.5 else f"{q} > {p}"),
                "reason": reason,
            }
    out = {
        "tasks": tasks,
        "tasks_left_out": left_out,
        "normalisation": norm,
        "kernels": {env: {p: per_task[env][p][0] for p in pens} for env in tasks},
        "seeds": {env: {p: len(per_task[env][p][1]) for p in pens} for env in tasks},
        "iqm": iqm,
        "probability_of_improvement": poi,
        "min_runs": min_runs,
        "method": (
            f"normalised scores (score - random) / (max - random); IQM and probability of "
            f"improvement (rliable) with {int(level * 100)}% stratified-bootstrap percentile "
            f"intervals, {reps} resamples; a pair decided by its interval at "
            f"{family_level:.4g} (Bonferroni over {pairs} pairs)"
        ),
    }
    out["sentence"] = describe_claim(out)
    return out


def describe_claim(claim) -> str:
    """One sentence: the IQMs, the decided and undecided probabilities of improvement."""
    n = len(claim["tasks"])
    iqm = ", ".join(
        f"{p} {v['estimate']:.2f} [{v['ci95'][0]:.2f}, {v['ci95'][1]:.2f}]"
        for p, v in claim["iqm"].items()
    )
    poi = []
    for pair, v in claim["probability_of_improvement"].items():
        p, q = pair.split(">")
        if v["decided"]:
            tag = f"(decided, {v['direction']})"
        elif v.get("reason", "").startswith("too few seeds"):
            tag = f"not decided ({v['reason']})"
        else:
            tag = "(not decided)"
        poi.append(
            f"P({p} > {q}) {v['estimate']:.2f} [{v['ci95'][0]:.2f}, {v['ci95'][1]:.2f}] {tag}"
        )
    observed = [e for e, b in claim["normalisation"].items() if b["source"] != TABLE]
    note = f"; normalised by the runs' observed min/max: {', '.join(observed)}" if observed else ""
    left = claim["tasks_left_out"]
    note += f"; left out: {', '.join(left)}" if left else ""
    return (
        f"Across {n} task{'s' * (n != 1)} ({', '.join(claim['tasks'])}), IQM of normalised "
        f"final returns (95% stratified bootstrap): {iqm}; {'; '.join(poi)}{note}."
    )
