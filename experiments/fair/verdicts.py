"""The report's verdict: one paragraph of prose from its numbers."""

from __future__ import annotations

import numpy as np

from experiments.fair.score import rank


def _fmt(x, digits=1):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:,.{digits}f}"


def _ci(ci, digits=1):
    return f"[{_fmt(ci[0], digits)}, {_fmt(ci[1], digits)}]"


def _first_points(entries: dict) -> dict:
    """``{entry: point}`` of a transfer's first points (the source's best: the comparison
    chosen before the run), each with its ``field``."""
    return {n: {"field": t["field"], **t["points"][0]} for n, t in entries.items()}


def _p(p) -> str:
    """A p value: three significant digits (more where rounding would cross 0.05),
    ``<0.0001`` below that, ``n/a`` when untested."""
    if p is None or not np.isfinite(p):
        return "n/a"
    if p < 1e-4:
        return "<0.0001"
    digits = 3
    while (p < 0.05) != (float(f"{p:.{digits}g}") < 0.05):
        digits += 1
    return f"{p:.{digits}g}"


def _margin(d) -> str:
    return f"±{_fmt((d.get('equivalence') or {}).get('margin'), 0)}"


def untested_why(d) -> str:
    """Why a comparison has no test: every seed at the maximum, or too few seeds."""
    why = d["reason"]
    return "every seed of both at the task's maximum" if why.startswith("tie") else why


def tests_said(d) -> str:
    """``"paired t, p 0.32, Holm 1; TOST at ±60 p <0.0001, Holm 0.0003: equivalent"``: the
    raw and Holm-adjusted p of the difference and of the equivalence, and the outcome."""
    if d.get("p") is None:
        return f"{d['method']}: {untested_why(d)}, not decided"
    said = f"{d['method']}, p {_p(d['p'])}, Holm {_p(d.get('p_holm'))}"
    outcome = d.get("outcome", "not decided")
    if outcome == "decided":
        return f"{said}: decided, {d['direction']}"
    eq = d.get("equivalence")
    if eq is None or eq.get("p") is None:
        said += "; no equivalence margin"
    else:
        said += f"; TOST at {_margin(d)} p {_p(eq['p'])}, Holm {_p(eq.get('p_holm'))}"
    if outcome == "equivalent":
        return f"{said}: equivalent"
    return f"{said}: not decided" + (", decided before Holm" if d["decided"] else "")


def _said(diffs: dict) -> str:
    """``"cim_paper -1.0 [-2.0, 0.1] (paired t, p 0.32, Holm 1; TOST ...: not decided); ..."``."""
    return "; ".join(
        f"{pair.split('-')[0]} {d['estimate']:+,.1f} {_ci(d['ci95'])} ({tests_said(d)})"
        for pair, d in diffs.items()
    )


def family_said(report) -> str:
    """The sentence that says what the decisions were adjusted over."""
    fam = report.get("family") or {}
    if not fam.get("tests"):
        return ""
    m = fam.get("equivalence_margin")
    tests = "its difference test" + (" and its equivalence test" if m is not None else "")
    margin = (
        f"equivalent means shown within ±{_fmt(m, 0)} (two one-sided paired t tests, TOST)"
        if m is not None
        else "no equivalence margin is set for this task, so nothing is called equivalent"
    )
    return (
        f"Decisions are Holm-adjusted over the report's {fam['tests']} tests (per comparison "
        f"with clip, in final return and in AUC, {tests}; family-wise error "
        f"{fam['alpha']:g}); {margin}; what is neither decided nor equivalent is not decided."
    )


def _grid_ran(report) -> bool:
    return any(p["updates_done"] for g in report["grid"].values() for p in g["points"])


def verdict(report) -> str:
    """One paragraph, from the report's numbers: the picks, best vs best, the sensitivity,
    then the transfer of other tasks' points. A comparison that only ran a transfer says
    only that."""
    parts = [tuning_verdict(report)] if _grid_ran(report) or not report["transfer"] else []
    for source, entries in report["transfer"].items():
        parts.append(transfer_verdict(report, source, entries))
    parts += [falls_said(f) for f in (report.get("falls") or {}).values()]
    said = family_said(report)
    return " ".join(parts + ([said] if said else []))


def falls_said(falls) -> str:
    """``"Fall rate (final return below 0): clip 1/5, kl 0/5 (Fisher p 1, Holm 1); ..."``."""
    rates = []
    for n, r in falls["rates"].items():
        t = falls["tests"].get(f"{n}-clip")
        test = f" (Fisher p {_p(t['p'])}, Holm {_p(t['p_holm'])})" if t else ""
        rates.append(f"{n} {r['falls']}/{r['seeds']}{test}")
    decided = [p.split("-")[0] for p, t in falls["tests"].items() if t["decided_holm"]]
    outcome = f"decided for {', '.join(decided)}" if decided else "no fall rate differs from clip's"
    return f"Fall rate (final return below {falls['below']:g}): {', '.join(rates)}: {outcome}."


def _best(k: int) -> str:
    return "best point" if k == 1 else f"{k} best points"


def transfer_verdict(report, source, entries) -> str:
    """The transfer of ``source``'s points: each entry at its best point of ``source``
    (the comparison chosen before the run), its best of them here, differences from clip."""
    task = report["task"]
    first = _first_points(entries)
    if any(p["status"] == "running" for t in entries.values() for p in t["points"]):
        done = sum(p["status"] != "running" for t in entries.values() for p in t["points"])
        total = sum(len(t["points"]) for t in entries.values())
        return f"The transfer of {source}'s points to {task} is not finished ({done}/{total})."
    seeds = report["fresh_seeds"]
    k = max(len(t["points"]) for t in entries.values())
    parts = [
        f"On {task}, {len(seeds)} fresh seeds, each entry at the {_best(k)} of {source} "
        f"(written down before the run). At {source}'s best point (mean final "
        "return, 95% t interval): "
        + ", ".join(
            f"{n} {p['field']}={p['value']:g} "
            + (
                f"diverged at update {p['diverged']['update']}"
                if p["diverged"]
                else f"{_fmt(p['final_mean'])} {_ci(p['final_ci95'])}"
            )
            for n, p in first.items()
        )
        + "."
    ]
    best = {n: rank(t["points"])[0] for n, t in entries.items()}
    if k > 1:
        parts.append(
            f"The best of the {k} here (picked on the same seeds, so an optimistic "
            "score, equally so for every entry): "
            + ", ".join(
                f"{n} {entries[n]['field']}={p['value']:g} {_fmt(p['final_mean'])}"
                for n, p in best.items()
            )
            + "."
        )
    diffs = report["transfer_differences"].get(source, {})
    if diffs.get("final"):
        parts.append(f"Differences from clip at {source}'s best points: " + _said(diffs["final"]))
        parts[-1] += "; in AUC per step: " + _said(diffs["auc"]) + "."
        parts += _outcomes(diffs["final"], diffs["auc"], f"With {source}'s settings", task)
    return " ".join(parts)


def _and(names) -> str:
    """``"a"``, ``"a and b"``, ``"a, b and c"``."""
    names = list(names)
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _outcomes(final: dict, auc: dict, lead: str, task: str) -> list[str]:
    """After Holm, in final return then in AUC per step: who beat Clip-PPO, whom it beat,
    who is equivalent to it (within the margin), what is not decided."""
    out = []
    for diffs, what in ((final, "in final return"), (auc, "in AUC per step")):
        if not diffs:
            continue
        won = [d["direction"] for d in diffs.values() if d.get("outcome") == "decided"]
        better = [w.split(" > ")[0] for w in won if w.endswith("> clip")]
        worse = [w.split(" > ")[1] for w in won if w.startswith("clip >")]
        same = [p.split("-")[0] for p, d in diffs.items() if d.get("outcome") == "equivalent"]
        top = [p.split("-")[0] for p, d in diffs.items() if d.get("p") is None]
        open_ = [
            p.split("-")[0]
            for p, d in diffs.items()
            if d.get("outcome", "not decided") == "not decided" and d.get("p") is not None
        ]
        if better:
            out.append(f"{lead} {_and(better)} beat Clip-PPO {what} on {task}.")
        if worse:
            out.append(f"{lead} Clip-PPO beat {_and(worse)} {what} on {task}.")
        if same:
            margin = _margin(diffs[f"{same[0]}-clip"])
            out.append(
                f"{lead} {_and(same)} {'is' if len(same) == 1 else 'are'} equivalent "
                f"to Clip-PPO {what} on {task} (within {margin})."
            )
        for names, why in (
            (open_, "neither a difference nor an equivalence is shown"),
            (top, f"{untested_why(diffs[top[0] + '-clip'])}: nothing to test" if top else ""),
        ):
            if names:
                out.append(
                    f"{lead} it is not decided how {_and(names)} "
                    f"compare{'s' * (len(names) == 1)} with Clip-PPO {what} on {task} ({why})."
                )
    return out


def tuning_verdict(report) -> str:
    """The grid, its picks and the best points on the fresh seeds, in one paragraph."""
    task = report["task"]
    grid = report["grid"]
    n_points = {n: len(g["points"]) for n, g in grid.items()}
    parts = [
        f"On {task}, each entry was tuned over {', '.join(f'{k} {n_points[k]}' for k in grid)} "
        f"points of its own coefficient on seeds {report['grid_seeds']}"
    ]
    spread = []
    for n, g in grid.items():
        means = [p["final_mean"] for p in g["points"] if np.isfinite(p["final_mean"])]
        if means:
            spread.append((max(means) - min(means), n))
    if len(spread) == 1:
        parts[-1] += f"; across its points the mean final return varied by {_fmt(spread[0][0])}"
    elif spread:
        spread.sort()
        parts[-1] += (
            "; across its points the mean final return varied least for "
            f"{spread[0][1]} ({_fmt(spread[0][0])}) and most for {spread[-1][1]} "
            f"({_fmt(spread[-1][0])})"
        )
    parts[-1] += "."
    lost = [
        f"{n} {g['field']}={p['value']:g} (update {p['diverged']['update']})"
        for n, g in grid.items()
        for p in g["points"]
        if p.get("diverged")
    ]
    if lost:
        parts.append(
            "Diverged (a non-finite loss or parameter stopped the run; ranked last): "
            + ", ".join(lost)
            + "."
        )
    if report["picks"] is None:
        parts.append("The grid stage is not finished: no point has been picked yet.")
        return " ".join(parts)
    fields = {n: g["field"] for n, g in grid.items()}
    parts.append(
        "The picks were "
        + ", ".join(f"{n} {fields[n]}={v:g}" for n, v in report["picks"].items())
        + "."
    )
    fresh = report["fresh"]
    if any(n not in fresh or fresh[n]["status"] == "running" for n in report["picks"]):
        parts.append("The fresh-seed stage is not finished.")
        return " ".join(parts)
    lost = [n for n in fresh if fresh[n]["diverged"]]
    if lost:
        parts.append(
            "On the fresh seeds the best point of "
            + ", ".join(f"{n} diverged at update {fresh[n]['diverged']['update']}" for n in lost)
            + "."
        )
    seeds = report["fresh_seeds"]
    order = sorted((n for n in fresh if n not in lost), key=lambda n: -fresh[n]["final_mean"])
    parts.append(
        f"On {len(seeds)} fresh seeds the best points reached (mean final return, 95% t "
        "interval) "
        + ", ".join(
            f"{n} {_fmt(fresh[n]['final_mean'])} {_ci(fresh[n]['final_ci95'])}" for n in order
        )
        + "."
    )
    diffs = report["differences"]
    said = _said(diffs)
    if said:
        parts.append("Differences from clip: " + said + ".")
        if report.get("auc_differences"):
            parts.append(
                "In area under the evaluation curve per step: "
                + _said(report["auc_differences"])
                + "."
            )
        parts += _outcomes(
            diffs, report.get("auc_differences", {}), "At an equal tuning budget", task
        )
    else:
        parts.append("Clip or no other entry ran, so nothing is compared with Clip.")
    return " ".join(parts)
