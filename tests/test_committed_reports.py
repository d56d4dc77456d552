"""The reports committed under docs/results regenerate byte for byte from their own JSON.

A refactor of the report code (verdicts, tables, statistics) must not change what the
committed reports say; a deliberate change regenerates them in the same commit.
"""

import glob
import json
import os

import pytest

from cimppo_jax.analysis import results
from experiments.fair.markdown import report_markdown
from experiments.fair.report import TASK_BOUNDS, TIE_TOLERANCE, versus_clip
from experiments.fair.verdicts import verdict

ROOT = os.path.join(os.path.dirname(__file__), "..", "docs", "results")
FAIR = sorted(glob.glob(os.path.join(ROOT, "fair-*")))


def test_committed_reports_are_found():
    assert len(FAIR) >= 4
    assert os.path.exists(os.path.join(ROOT, "fig5-paper", "summary.json"))


@pytest.mark.parametrize("out", FAIR, ids=os.path.basename)
def test_fair_report_regenerates(out):
    with open(os.path.join(out, "report.json")) as f:
        report = json.load(f)
    with open(os.path.join(out, "report.md")) as f:
        markdown = f.read()
    assert verdict(report) == report["verdict"]
    assert report_markdown(report) == markdown
    bounds = TASK_BOUNDS.get(report["task"])
    task_max, tol = (
        (None, 0.0) if bounds is None else (bounds[1], TIE_TOLERANCE * abs(bounds[1] - bounds[0]))
    )
    names = [n for n in report["fresh"] if n != "clip"]
    final, auc = versus_clip(report["fresh"], task_max, tol, names)
    assert results.strict_json(final) == report["differences"]
    assert results.strict_json(auc) == report["auc_differences"]


def test_fig5_claim_regenerates():
    out = os.path.join(ROOT, "fig5-paper")
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    claim = results.claim_of(summary, None)
    text = json.dumps(results.strict_json(claim), indent=2, allow_nan=False)
    with open(os.path.join(out, "claim.json")) as f:
        assert text == f.read()
