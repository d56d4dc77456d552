"""The fall rate: on a task whose runs end in two modes (BipedalWalker: a policy walks, at
about 260, or falls, at about -70 to -110), how many seeds of each entry ended below the
task's line (:attr:`cimppo_jax.tasks.TaskInfo.fall_below`), each entry against clip by
Fisher's exact test (two-sided), Holm-adjusted over these tests alone: a secondary family
beside the report's, which it does not change."""

from __future__ import annotations

from scipy import stats

from cimppo_jax.analysis.stats import ALPHA, holm

METHOD = "Fisher's exact test, two-sided; Holm over the fall-rate tests"


def _count(point, below) -> dict:
    finals = list(point["final"].values())
    return {"falls": sum(f < below for f in finals), "seeds": len(finals)}


def fall_rates(points: dict, below, names) -> dict:
    """``{"below", "method", "rates": {entry: {falls, seeds}}, "tests": {"<n>-clip": ...}}``
    of the complete ``points`` (``{entry: point}``, as :func:`versus_clip` takes them);
    each test holds Fisher's ``p``, ``p_holm`` and ``decided_holm`` at :data:`ALPHA`.
    ``{}`` when ``below`` is ``None`` or clip has no complete point."""
    clip = points.get("clip")
    if below is None or clip is None or not clip["complete"]:
        return {}
    rates = {"clip": _count(clip, below)}
    for n in names:
        if n in points and points[n]["complete"]:
            rates[n] = _count(points[n], below)
    c = rates["clip"]
    tests = {}
    for n, r in rates.items():
        if n == "clip":
            continue
        table = [[r["falls"], r["seeds"] - r["falls"]], [c["falls"], c["seeds"] - c["falls"]]]
        tests[f"{n}-clip"] = {"p": float(stats.fisher_exact(table)[1])}
    for t, adj in zip(tests.values(), holm([t["p"] for t in tests.values()]), strict=True):
        t["p_holm"] = adj
        t["decided_holm"] = adj < ALPHA
    return {"below": below, "method": METHOD, "rates": rates, "tests": tests}
