"""The comparison's ``config.json`` (:mod:`experiments.fair.record`): one Run record per
entry, and the earlier layout of every committed comparison read as the same record."""

from __future__ import annotations

import copy
import glob
import json
import os

import pytest

from cimppo_jax import analysis
from cimppo_jax.runs.configio import dict_diff
from experiments.fair import record as fair_record
from experiments.fair.plan import prepare_out

ROOT = os.path.join(os.path.dirname(__file__), "..", "docs", "results")
COMMITTED = sorted(glob.glob(os.path.join(ROOT, "fair-*", "config.json")))


def _has_path(tree, dotted):
    for part in dotted.split("."):
        if not isinstance(tree, dict) or part not in tree:
            return False
        tree = tree[part]
    return True


def test_committed_records_are_found():
    assert len(COMMITTED) >= 5


@pytest.mark.parametrize("path", COMMITTED, ids=lambda p: os.path.basename(os.path.dirname(p)))
def test_a_committed_record_reads_as_one_run_per_entry(path):
    saved = analysis.load_json(path)
    record = fair_record.normalise(saved, path)
    assert record["layout"] == fair_record.LAYOUT
    assert [r["penalty"] for r in record["runs"]] == record["entries"]
    for name in record["entries"]:
        run = fair_record.entry_run(record, name)
        stored = fair_record.run_record(record, name)
        # A faithful round trip, but for config fields added since, at their defaults.
        for key, _, _ in dict_diff(run.record(), stored):
            assert not _has_path(stored, key), f"{name}: {key} rebuilt differently"
        field, values = fair_record.swept(record, name)
        if "grids" in saved:  # the earlier layout: every table says what the Run does
            assert saved["grids"][name] == {"field": field, "values": values}
            assert run.config.num_updates == saved["num_updates"][name]
            assert run.config.steps_per_update == saved["steps_per_update"][name]
            assert list(run.seeds) == saved["grid_seeds"]
            assert run.options.eval_every == saved["options"][name]["eval_every"]
    assert fair_record.normalise(record) is record  # the current layout is read as it is


def test_a_record_of_neither_layout_is_refused_in_one_line():
    with pytest.raises(ValueError, match="x/config.json is not a fair comparison's record"):
        fair_record.normalise({"task": "t", "cells": []}, "x/config.json")
    old = analysis.load_json(COMMITTED[0])
    del old["configs"]  # an earlier record with a table missing
    with pytest.raises(ValueError, match="layout None") as e:
        fair_record.normalise(old)
    assert "\n" not in str(e.value)


def _plan(tmp_path, record):
    from types import SimpleNamespace

    return SimpleNamespace(out=str(tmp_path), record=record)


def test_an_out_in_the_earlier_layout_resumes_and_a_changed_one_is_refused(tmp_path):
    # prepare_out compares the plan's record with the one --out holds, in either layout.
    old = analysis.load_json(COMMITTED[0])
    (tmp_path / "config.json").write_text(json.dumps(old))
    current = {k: v for k, v in fair_record.normalise(copy.deepcopy(old)).items()}
    for key in ("command", "versions", "created"):
        current.pop(key, None)
    prepare_out(_plan(tmp_path, current), resume=True, argv=[])  # the same: nothing raised
    assert json.loads((tmp_path / "config.json").read_text()) == old  # and nothing rewritten
    name = current["entries"][0]
    changed = copy.deepcopy(current)
    fair_record.run_record(changed, name)["config"]["total_steps"] += 1
    with pytest.raises(ValueError, match="holds another comparison: runs"):
        prepare_out(_plan(tmp_path, changed), resume=True, argv=[])
    (tmp_path / "config.json").write_text(json.dumps({"layout": 9}))
    with pytest.raises(ValueError, match="not a fair comparison's record.*choose another --out"):
        prepare_out(_plan(tmp_path, current), resume=True, argv=[])
