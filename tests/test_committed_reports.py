"""The reports committed under docs/results regenerate byte for byte from their own JSON.

A refactor of the report code (verdicts, tables, statistics) must not change what the
committed reports say; a deliberate change regenerates them in the same commit
(``python -m experiments.fair --regenerate --out docs/results/fair-...``: the runs are not
in the repository, so the comparisons are decided again from the points report.json keeps).
"""

import copy
import glob
import json
import os
import re

import pytest

from cimppo_jax.analysis import results
from experiments.fair.markdown import report_markdown
from experiments.fair.report import decide
from experiments.fair.verdicts import verdict


def _has(out, name):
    return os.path.exists(os.path.join(out, name))


ROOT = os.path.join(os.path.dirname(__file__), "..", "docs", "results")
#: The comparisons with a report; one in progress holds its PLAN.md (and picks, rows) only.
FAIR = sorted(d for d in glob.glob(os.path.join(ROOT, "fair-*")) if _has(d, "report.json"))

#: What :func:`decide` computes from the points; a committed report must not need them.
DERIVED = (
    "differences",
    "auc_differences",
    "transfer_differences",
    "falls",
    "family",
    "verdict",
)


def test_committed_reports_are_found():
    assert len(FAIR) >= 4
    for out in glob.glob(os.path.join(ROOT, "fair-*")):
        assert _has(out, "report.json") or _has(out, "PLAN.md"), f"{out}: no report, no plan"
    assert os.path.exists(os.path.join(ROOT, "fig5-paper", "summary.json"))


def _committed(out):
    with open(os.path.join(out, "report.json")) as f:
        text = f.read()
    with open(os.path.join(out, "report.md")) as f:
        return text, f.read()


@pytest.mark.parametrize("out", FAIR, ids=os.path.basename)
def test_fair_report_regenerates(out):
    text, markdown = _committed(out)
    report = json.loads(text)
    assert verdict(report) == report["verdict"]
    assert report_markdown(report) == markdown
    points_only = {k: v for k, v in copy.deepcopy(report).items() if k not in DERIVED}
    again = decide(points_only)
    assert json.dumps(results.strict_json(again), indent=2, allow_nan=False) == text
    assert report_markdown(again) == markdown


@pytest.mark.parametrize("out", FAIR, ids=os.path.basename)
def test_fair_verdicts_say_equal_only_from_an_equivalence_test(out):
    _, markdown = _committed(out)
    report = json.loads(_committed(out)[0])
    words = re.compile(r"\b(tie|ties|tied|equal|keeps up|matches|indistinguishable)\b", re.I)
    said = re.sub(r"an equal tuning budget|equally so", "", report["verdict"])
    assert not words.findall(said)
    fam = report["family"]
    assert fam["method"] == "Holm" and fam["alpha"] == 0.05 and fam["tests"] > 0
    tests = [*report["differences"].values(), *report["auc_differences"].values()]
    tests += [
        d
        for t in report["transfer_differences"].values()
        for d in (*t["final"].values(), *t["auc"].values())
    ]
    for d in tests:
        eq = d["equivalence"]
        assert d["outcome"] != "equivalent" or eq["p_holm"] < 0.05
        assert d["outcome"] != "decided" or d["p_holm"] < 0.05
        assert d["p"] is None or d["p_holm"] >= d["p"]
    assert "Holm-adjusted over the report's" in markdown


def test_fig5_claim_regenerates():
    out = os.path.join(ROOT, "fig5-paper")
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    claim = results.claim_of(summary, None)
    text = json.dumps(results.strict_json(claim), indent=2, allow_nan=False)
    with open(os.path.join(out, "claim.json")) as f:
        assert text == f.read()


def _grid_done(out):
    # A grid-only comparison (--stage grid) ends with its picks.json; any other goes on.
    with open(os.path.join(out, "config.json")) as f:
        return _has(out, "picks.json") and "--stage grid" in json.load(f).get("command", "")


#: Comparisons in progress (no report; a grid-only one: no picks.json either): a later
#: session continues them from their committed rows.
IN_PROGRESS = sorted(
    d
    for d in glob.glob(os.path.join(ROOT, "fair-*"))
    if _has(d, "config.json") and not (_has(d, "report.json") or _grid_done(d))
)


@pytest.mark.parametrize("out", IN_PROGRESS, ids=os.path.basename)
def test_a_comparison_in_progress_still_resumes_at_this_code(out):
    # prepare_out refuses a --resume whose plan differs from config.json in anything it
    # compares: a change to the configs or to the recorded run options would strand it.
    from cimppo_jax import analysis
    from cimppo_jax.runs.configio import dict_diff
    from experiments.fair.cli import build_parser
    from experiments.fair.plan import NOT_COMPARED, make_plan
    from experiments.fair.record import normalise

    saved = normalise(analysis.load_json(os.path.join(out, "config.json")))
    prefix = "python -m experiments.fair_comparison "
    assert saved["command"].startswith(prefix)
    plan = make_plan(build_parser().parse_args(saved["command"][len(prefix) :].split()))
    was = {k: v for k, v in saved.items() if k not in NOT_COMPARED}
    assert dict_diff(was, plan.record) == []
