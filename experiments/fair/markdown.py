"""``report.md``: the verdict, then the tables of the grid, the fresh seeds, the transfers
and the speed."""

from __future__ import annotations

import re

from experiments.fair.verdicts import _best, _ci, _fmt, _grid_ran, _p, untested_why


def _point_table(points, field) -> list[str]:
    lines = [
        f"| {field} | seeds | final eval return (95% t) | AUC / step (95% t) "
        "| mean approx_kl | complete |",
        "|---:|---:|---|---|---:|:---:|",
    ]
    for p in points:
        if p.get("diverged"):
            lines.append(
                f"| {p['value']:g} | 0 | diverged | n/a | {_fmt(p['approx_kl_mean'], 4)} "
                f"| diverged at update {p['diverged']['update']} |"
            )
            continue
        lines.append(
            f"| {p['value']:g} | {len(p['final'])} "
            f"| {_fmt(p['final_mean'])} {_ci(p['final_ci95'])} "
            f"| {_fmt(p['auc_mean'])} {_ci(p['auc_ci95'])} | {_fmt(p['approx_kl_mean'], 4)} "
            f"| {'yes' if p['complete'] else 'no (update ' + str(p['updates_done']) + ')'} |"
        )
    return lines


def _safe(name: str) -> str:
    """A file-name part of a task name (``Pendulum-v1`` stays, ``a/b`` -> ``a_b``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)


def _difference_table(final: dict, auc: dict) -> list[str]:
    if not final:
        return []
    lines = [
        "",
        "| difference (paired by seed) | measure | estimate, 95% interval | p | Holm p "
        "| TOST: margin, 90% interval, p | Holm p | outcome (after Holm) |",
        "|---|---|---|---:|---:|---|---:|---|",
    ]

    def row(pair, d, what):
        eq = d.get("equivalence") or {}
        tost = (
            f"±{_fmt(eq['margin'], 0)}, {_ci(eq['ci90'])}, {_p(eq['p'])} | {_p(eq.get('p_holm'))}"
            if eq.get("p") is not None
            else "not tested | n/a"
        )
        outcome = d.get("outcome", "not decided")
        if outcome == "decided":
            outcome = f"decided, {d['direction']}"
        elif d.get("p") is None:
            outcome = f"not decided ({untested_why(d)})"
        elif d["decided"]:
            outcome += " (decided before Holm)"
        return (
            f"| {pair.replace('-', ' - ')} ({d['method']}) | {what} | {d['estimate']:+,.1f} "
            f"{_ci(d['ci95'])} | {_p(d.get('p'))} | {_p(d.get('p_holm'))} | {tost} | {outcome} |"
        )

    for pair, d in final.items():
        lines.append(row(pair, d, "final return"))
        if pair in auc:
            lines.append(row(pair, auc[pair], "AUC / step"))
    return lines


def _falls_table(falls) -> list[str]:
    if not falls:
        return []
    lines = [
        "",
        f"Fall rate (a final return below {falls['below']:g}; {falls['method']}):",
        "",
        "| entry | falls / seeds | against clip: p | Holm p |",
        "|---|---:|---:|---:|",
    ]
    for n, r in falls["rates"].items():
        t = falls["tests"].get(f"{n}-clip")
        ps = f"{_p(t['p'])} | {_p(t['p_holm'])}" if t else "n/a | n/a"
        lines.append(f"| {n} | {r['falls']} / {r['seeds']} | {ps} |")
    return lines


def report_markdown(report) -> str:
    task = report["task"]
    lines = [
        f"# Fair comparison on {task}",
        "",
        f"Grid seeds {report['grid_seeds']}, fresh seeds {report['fresh_seeds']}; env steps per "
        "run: " + ", ".join(f"{n} {s:,}" for n, s in report["total_steps"].items()) + ".",
        "Final return: the last deterministic evaluation. AUC / step: the area under the "
        "evaluation curve divided by the steps it spans (a mean return over training). "
        "approx_kl: the mean per-update approximate KL over training.",
        "",
        "## Verdict",
        "",
        report["verdict"],
        "",
    ]
    picks = report["picks"] or {}
    if _grid_ran(report) or not report["transfer"]:
        lines.append("## Grid (sensitivity: plots/sensitivity.png)")
        for n, g in report["grid"].items():
            best = f" (picked {g['field']}={picks[n]:g})" if n in picks else ""
            lines += ["", f"### {n}{best}", "", *_point_table(g["points"], g["field"])]
    if report["fresh"]:
        lines += [
            "",
            "## Best vs best on the fresh seeds (curves: plots/fresh_curves.png)",
            "",
            "| entry | point | seeds | final eval return (95% t) | AUC / step | mean approx_kl |",
            "|---|---|---:|---|---|---:|",
        ]
        for n, f in report["fresh"].items():
            if f.get("diverged"):
                lines.append(
                    f"| {n} | {f['field']}={f['value']:g} | 0 | diverged at update "
                    f"{f['diverged']['update']} | n/a | {_fmt(f['approx_kl_mean'], 4)} |"
                )
                continue
            lines.append(
                f"| {n} | {f['field']}={f['value']:g} | {len(f['final'])} | "
                f"{_fmt(f['final_mean'])} {_ci(f['final_ci95'])} | {_fmt(f['auc_mean'])} | "
                f"{_fmt(f['approx_kl_mean'], 4)} |"
            )
        lines += _difference_table(report["differences"], report.get("auc_differences", {}))
        lines += _falls_table(report.get("falls", {}).get("fresh"))
    for source, entries in report["transfer"].items():
        name = _safe(source)
        k = max(len(t["points"]) for t in entries.values())
        lines += [
            "",
            f"## Transfer: the {_best(k)} of {source}, fresh seeds "
            f"(plots/transfer_{name}.png, curves of the first points: "
            f"plots/transfer_{name}_curves.png)",
        ]
        for n, t in entries.items():
            lines += ["", f"### {n}", "", *_point_table(t["points"], t["field"])]
        diffs = report.get("transfer_differences", {}).get(source, {})
        if diffs.get("final"):
            lines += ["", f"Each entry at {source}'s best point (the first row above):"]
            lines += _difference_table(diffs["final"], diffs["auc"])
        lines += _falls_table(report.get("falls", {}).get(source))
    if report["rates"]:
        lines += [
            "",
            "## Speed",
            "",
            "| run | env steps | wall (s) | env-steps/s (compile included) "
            "| median chunk steps/s |",
            "|---|---:|---:|---:|---:|",
        ]
        for name, r in report["rates"].items():
            lines.append(
                f"| {name} | {r['env_steps']:,} | {_fmt(r['wall_s'], 0)} | "
                f"{_fmt(r['env_steps_per_s'], 0)} | {_fmt(r.get('median_chunk_sps'), 0)} |"
            )
    return "\n".join(lines) + "\n"
