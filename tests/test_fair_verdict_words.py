"""The words of the equal-budget comparison's verdicts: "beat" only for a difference that
holds after Holm, "equivalent" only from the equivalence test, else "not decided"."""

import pytest

from experiments.fair.markdown import report_markdown
from experiments.fair.report import decide

SEEDS = [100, 101, 102, 103, 104]
CLIP = [-170.0, -160.0, -180.0, -150.0, -175.0]


def _point(value, finals):
    final = dict(zip(SEEDS, finals, strict=True))
    mean = sum(finals) / len(finals)
    return {
        "field": "alpha",
        "value": value,
        "final": final,
        "final_mean": mean,
        "final_ci95": [mean - 1, mean + 1],
        "auc": dict(final),
        "auc_mean": mean,
        "auc_ci95": [mean - 1, mean + 1],
        "approx_kl_mean": 0.01,
        "updates_done": 10,
        "complete": True,
        "status": "complete",
        "diverged": None,
    }


def _report(task="Pendulum-v1"):
    # Pendulum-v1's margin is 60: close is inside it, far is decided, wide is neither.
    entries = {
        "clip": CLIP,
        "close": [c + d for c, d in zip(CLIP, [2, -3, 1, 0, -2], strict=True)],
        "far": [c - 500 + d for c, d in zip(CLIP, [10, -10, 5, 0, -5], strict=True)],
        "wide": [c + d for c, d in zip(CLIP, [150, -120, 90, -140, 40], strict=True)],
    }
    fresh = {n: _point(1.0, v) for n, v in entries.items()}
    return {
        "task": task,
        "grid_seeds": [0, 1, 2],
        "fresh_seeds": SEEDS,
        "total_steps": dict.fromkeys(entries, 1000),
        "grid": {n: {"field": "alpha", "points": [fresh[n]]} for n in entries},
        "picks": dict.fromkeys(entries, 1.0),
        "fresh": fresh,
        "transfer": {},
        "rates": {},
    }


def test_equivalent_decided_and_neither():
    report = decide(_report())
    d = report["differences"]
    assert [d[f"{n}-clip"]["outcome"] for n in ("close", "far", "wide")] == [
        "equivalent",
        "decided",
        "not decided",
    ]
    assert report["family"]["tests"] == 12 and report["family"]["equivalence_margin"] == 60.0
    v = report["verdict"]
    assert "At an equal tuning budget Clip-PPO beat far in final return on Pendulum-v1." in v
    assert "close is equivalent to Clip-PPO in final return on Pendulum-v1 (within ±60)." in v
    assert "it is not decided how wide compares with Clip-PPO in final return" in v
    assert "Holm-adjusted over the report's 12 tests" in v
    md = report_markdown(report)
    assert "| close - clip (paired t) | final return | " in md and "| equivalent |" in md
    assert "| decided, clip > far |" in md


def test_no_margin_no_equivalence():
    # ant has no equivalence margin: a close entry is not decided, never "equivalent".
    report = decide(_report("ant"))
    d = report["differences"]
    assert d["close-clip"]["outcome"] == "not decided" and "equivalence" not in d["close-clip"]
    assert d["far-clip"]["outcome"] == "decided" and report["family"]["tests"] == 6
    assert "nothing is called equivalent" in report["verdict"]
    assert "equivalent to Clip-PPO" not in report["verdict"]


@pytest.mark.parametrize("task", ["Pendulum-v1", "ant"])
def test_decide_is_stable(task):
    once = decide(_report(task))
    assert decide(dict(once)) == once
