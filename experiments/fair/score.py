"""Scores of the points (final return, area under the curve, KL), their ranking, and the
picks: ``picks.json`` and ``transfer_picks.json``."""

from __future__ import annotations

import json
import math
import os

import numpy as np

from cimppo_jax import analysis
from cimppo_jax.analysis.stats import t_interval
from cimppo_jax.ppo.grid import grid_points, stack_hparams
from cimppo_jax.runs.configio import dict_diff
from experiments.fair.plan import TRANSFER_POINTS, Plan
from experiments.fair.rows import _by_run, _f, diverged_points, stage_rows


def eval_auc(steps, returns) -> float:
    """The area under the evaluation curve over the steps it spans, per step.

    ``trapz(returns, steps) / (steps[-1] - steps[0])``: the mean evaluation return over
    training (a single evaluation: that return; none: NaN). Training starts at no
    evaluation, so the area starts at the first one.
    """
    s, r = np.asarray(steps, float), np.asarray(returns, float)
    ok = np.isfinite(s) & np.isfinite(r)
    s, r = s[ok], r[ok]
    if s.size == 0:
        return float("nan")
    if s.size == 1 or s[-1] == s[0]:
        return float(r[-1])
    return float(np.sum((r[1:] + r[:-1]) / 2 * np.diff(s)) / (s[-1] - s[0]))


def _mean_ci(values: dict):
    v = np.asarray([x for x in values.values() if np.isfinite(x)], float)
    mean = float(v.mean()) if v.size else float("nan")
    return mean, list(t_interval(v))


def point_stats(rows, field, values, seeds, num_updates, diverged=None) -> list[dict]:
    """Per point of ``values``: its seeds' final evaluation, area under the curve, KL.

    ``final``, ``auc``, ``approx_kl``: ``{seed: value}``; a seed's final return is its last
    evaluation, ``approx_kl`` its mean over the logged updates. ``*_mean`` and ``*_ci95``
    (Student t, :func:`cimppo_jax.analysis.stats.t_interval`) are over the seeds;
    ``complete`` says whether every seed reached ``num_updates``. ``diverged``
    (``{index: record}``, :func:`diverged_points`): those points went non-finite and
    stopped, so they have no final return nor area (``diverged`` holds the record,
    ``None`` elsewhere). ``status``: ``"complete"``, ``"diverged"`` or ``"running"``.
    """
    runs = _by_run(rows, field, values)
    diverged = diverged or {}
    out = []
    for i, value in enumerate(values):
        final, auc, kl, done = {}, {}, {}, []
        for s in seeds:
            rs = runs.get((i, s), [])
            done.append(int(rs[-1]["update"]) if rs else 0)
            ev = [(_f(r["step"]), _f(r["eval_return"])) for r in rs if r.get("eval_return")]
            if ev and i not in diverged:  # a stopped run has no final return
                final[s] = ev[-1][1]
                auc[s] = eval_auc(*zip(*ev, strict=True))
            k = np.array([_f(r.get("approx_kl")) for r in rs])
            if np.isfinite(k).any():
                kl[s] = float(np.nanmean(k))
        fm, fci = _mean_ci(final)
        am, aci = _mean_ci(auc)
        km, kci = _mean_ci(kl)
        complete = min(done) >= num_updates and len(final) == len(seeds)
        status = "diverged" if i in diverged else "complete" if complete else "running"
        out.append(
            {
                "value": value,
                "final": final,
                "final_mean": fm,
                "final_ci95": fci,
                "auc": auc,
                "auc_mean": am,
                "auc_ci95": aci,
                "approx_kl": kl,
                "approx_kl_mean": km,
                "approx_kl_ci95": kci,
                "updates_done": min(done),
                "complete": complete,
                "status": status,
                "diverged": diverged.get(i),
            }
        )
    return out


def rank(points: list[dict]) -> list[dict]:
    """``points`` best first: by mean final return, then area under the curve; NaN last,
    diverged points after every other (the later they stopped, the better)."""

    def key(p):
        f, a = p["final_mean"], p["auc_mean"]
        stopped = -p["updates_done"] if p.get("diverged") else 0
        return (
            bool(p.get("diverged")),
            stopped,
            -f if np.isfinite(f) else math.inf,
            -a if np.isfinite(a) else math.inf,
        )

    return sorted(points, key=key)


def grid_scores(plan: Plan) -> dict:
    """``{entry: [point stats]}`` of the grid stage (see :func:`point_stats`)."""
    out = {}
    for e in plan.entries:
        run_dir = os.path.join(plan.out, "grid", e.name)
        out[e.name] = point_stats(
            stage_rows(run_dir, e.field, e.values),
            e.field,
            e.values,
            plan.grid_seeds,
            e.config.num_updates,
            diverged_points(run_dir, e.field, e.values),
        )
    return out


def write_picks(plan: Plan) -> dict:
    """``picks.json``: each entry's best grid point and its ranking, once the grid is done.

    A diverged point ranks last (``diverged``: the update it stopped at, else ``None``); an
    entry whose every point diverged has nothing to pick (ValueError). Never rewritten: a
    ``picks.json`` already there is what the later stages use.
    """
    path = os.path.join(plan.out, "picks.json")
    if os.path.exists(path):
        return analysis.load_json(path)
    scores = grid_scores(plan)
    short = [n for n, pts in scores.items() if any(p["status"] == "running" for p in pts)]
    if short:
        raise ValueError(
            f"the grid stage of {short} is not finished; run --stage grid first (in {plan.out!r})"
        )
    lost = [n for n, pts in scores.items() if all(p["diverged"] for p in pts)]
    if lost:
        raise ValueError(
            f"every grid point of {lost} diverged, so there is no best point to pick; "
            f"see the report in {plan.out!r} and choose another grid"
        )
    picks = {
        "task": plan.task,
        "seeds": plan.grid_seeds,
        "rule": "highest mean final deterministic evaluation return over the grid seeds; "
        "ties broken by the area under the evaluation curve",
        "entries": {},
    }
    for e in plan.entries:
        keys = ("value", "final_mean", "final_ci95", "auc_mean", "approx_kl_mean")
        ranking = [
            {
                **{k: p[k] for k in keys},
                "diverged": p["diverged"]["update"] if p["diverged"] else None,
            }
            for p in rank(scores[e.name])
        ]
        picks["entries"][e.name] = {
            "field": e.field,
            "best": ranking[0]["value"],
            "ranking": ranking,
        }
    analysis.write_json(path, picks)
    print(
        "picks: "
        + ", ".join(f"{n} {d['field']}={d['best']:g}" for n, d in picks["entries"].items())
        + f" -> {path}",
        flush=True,
    )
    return picks


def transfer_picks(plan: Plan, sources, points: int = TRANSFER_POINTS) -> dict:
    """``{source task: {entry: [values]}}``: the ``points`` best grid points of each entry
    in each source's ``picks.json`` (ValueError naming what is missing)."""
    out = {}
    for d in sources:
        picks = analysis.load_json(os.path.join(d, "picks.json"))
        task = picks.get("task")
        missing = [n for n in plan.record["entries"] if n not in picks.get("entries", {})]
        if missing:
            raise ValueError(f"--transfer-from {d!r}: its picks.json has no entries {missing}")
        if task in out:
            raise ValueError(f"--transfer-from names two comparisons of {task!r}")
        out[task] = {
            "source": os.fspath(d),
            "entries": {
                n: [p["value"] for p in picks["entries"][n]["ranking"] if not p.get("diverged")][
                    :points
                ]
                for n in plan.record["entries"]
            },
        }
        for n, values in out[task]["entries"].items():
            field = plan.entry(n).field
            if picks["entries"][n]["field"] != field:
                raise ValueError(
                    f"--transfer-from {d!r}: {n} swept {picks['entries'][n]['field']!r}, "
                    f"here {field!r}"
                )
            stack_hparams(plan.entry(n).config.hparams, grid_points({field: values}))
    return out


def write_transfer_picks(plan: Plan, picks: dict) -> None:
    """``transfer_picks.json`` (before the transfer runs); another one there is refused."""
    path = os.path.join(plan.out, "transfer_picks.json")
    if os.path.exists(path):
        saved = analysis.load_json(path)
        diffs = dict_diff(saved, json.loads(json.dumps(picks)))
        if diffs:
            key, a, b = diffs[0]
            raise ValueError(f"{path} holds other transfer points: {key} was {a!r}, now {b!r}")
        return
    analysis.write_json(path, picks)
