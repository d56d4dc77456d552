"""The fall rate of a bimodal task: counts below the task's line, Fisher's exact test
against clip, Holm over those tests alone, in the report only where the task has a line."""

from __future__ import annotations

import pytest
from scipy import stats

from experiments.fair.falls import fall_rates
from experiments.fair.markdown import report_markdown
from experiments.fair.report import FALL_LINES, decide


def _point(finals, value=0.1, complete=True):
    final = dict(enumerate(finals))
    return {
        "value": value,
        "final": final,
        "final_mean": sum(finals) / len(finals),
        "final_ci95": [0.0, 1.0],
        "auc": dict(final),
        "auc_mean": sum(finals) / len(finals),
        "auc_ci95": [0.0, 1.0],
        "approx_kl": {},
        "approx_kl_mean": 0.01,
        "complete": complete,
        "status": "complete" if complete else "running",
        "updates_done": 10,
        "diverged": None,
    }


WALK, FALL = 260.0, -90.0


def test_counts_fisher_and_holm():
    points = {
        "clip": _point([WALK] * 9 + [FALL]),
        "kl": _point([WALK] * 2 + [FALL] * 8),
        "cim_authors": _point([WALK] * 10),
        "cim_paper": _point([FALL] * 10, complete=False),  # not finished: left out
    }
    out = fall_rates(points, 0.0, ["kl", "cim_authors", "cim_paper"])
    assert out["rates"] == {
        "clip": {"falls": 1, "seeds": 10},
        "kl": {"falls": 8, "seeds": 10},
        "cim_authors": {"falls": 0, "seeds": 10},
    }
    p_kl = stats.fisher_exact([[8, 2], [1, 9]])[1]
    assert out["tests"]["kl-clip"]["p"] == pytest.approx(p_kl)
    assert out["tests"]["cim_authors-clip"]["p"] == pytest.approx(1.0)
    assert out["tests"]["kl-clip"]["p_holm"] == pytest.approx(2 * p_kl)  # the smaller of 2
    assert out["tests"]["kl-clip"]["decided_holm"] and p_kl < 0.025
    assert not out["tests"]["cim_authors-clip"]["decided_holm"]
    # Exactly at the line is not a fall; no line or no complete clip: nothing.
    assert fall_rates({"clip": _point([0.0, 0.0])}, 0.0, [])["rates"]["clip"]["falls"] == 0
    assert fall_rates(points, None, ["kl"]) == {}
    assert fall_rates({"kl": points["kl"]}, 0.0, ["kl"]) == {}


def _report(task):
    fresh = {"clip": _point([WALK] * 4 + [FALL]), "kl": _point([FALL] * 4 + [WALK])}
    return {
        "task": task,
        "grid_seeds": [0],
        "fresh_seeds": [0, 1, 2, 3, 4],
        "total_steps": {"clip": 100, "kl": 100},
        "grid": {n: {"field": "x", "points": []} for n in fresh},
        "picks": {"clip": 0.1, "kl": 0.1},
        "fresh": {n: {"field": "x", **p} for n, p in fresh.items()},
        "transfer": {},
        "rates": {},
    }


def test_the_report_has_fall_rates_only_where_the_task_has_a_line():
    assert FALL_LINES["BipedalWalker-v3"] == 0.0 and "Pendulum-v1" not in FALL_LINES
    report = decide(_report("BipedalWalker-v3"))
    rates = report["falls"]["fresh"]["rates"]
    assert rates == {"clip": {"falls": 1, "seeds": 5}, "kl": {"falls": 4, "seeds": 5}}
    assert "Fall rate (final return below 0): clip 1/5, kl 4/5" in report["verdict"]
    assert "| kl | 4 / 5 |" in report_markdown(report)
    assert (
        report["family"]["comparisons"] == decide(_report("Pendulum-v1"))["family"]["comparisons"]
    )  # a family of its own: the report's Holm family is unchanged
    assert "falls" not in decide(_report("Pendulum-v1"))
