"""Run labels: one name per penalty for runs, ``--penalty``, the comparison and the plots."""

from __future__ import annotations

import os
import re

import pytest

from cimppo_jax import CIM_VARIANTS, PenaltyConfig, cim_variant
from cimppo_jax.penalties import PENALTIES
from cimppo_jax.penalties.labels import (
    Label,
    get_label,
    label_of_variant,
    labels,
    named_penalty,
    register_label,
    unregister_label,
)
from experiments import sweep
from experiments.fair.plan import ENTRIES, GRIDS

ROOT = os.path.join(os.path.dirname(__file__), "..")


def test_every_penalty_and_every_cim_variant_has_one_label():
    table = labels()
    assert set(PENALTIES) <= set(table)
    for variant in CIM_VARIANTS:
        name = label_of_variant(variant)
        assert table[name].variant == variant
        assert named_penalty(name, "biweight") == cim_variant(variant, kernel="biweight")
    assert label_of_variant("squared") == "cim" and label_of_variant("authors") == "cim_authors"
    # A penalty's own label carries no defaults: the config is PenaltyConfig's.
    assert named_penalty("kl", "laplace") == PenaltyConfig(penalty="kl", kernel="laplace")


def test_the_comparison_entries_come_from_the_table():
    assert list(ENTRIES) == ["clip", "kl", "cim_paper", "cim_authors", "cim_adaptive"]
    assert [n for n, lb in labels().items() if lb.entry] == list(ENTRIES)
    # cim_authors is tuned as the penalty it runs (the literal quadratic), cim_paper as cim.
    assert ENTRIES["cim_authors"] == ("cim_quadratic", "authors", "alpha")
    assert GRIDS["cim_authors"] == PENALTIES["cim_quadratic"].tuning[1]
    assert GRIDS["cim_paper"] == PENALTIES["cim"].tuning[1]


def test_unknown_label_is_one_line_with_the_choices():
    with pytest.raises(ValueError, match=r"invalid penalty 'cim_nope'; valid choices are \[") as e:
        get_label("cim_nope")
    assert "\n" not in str(e.value) and "cim_authors" in str(e.value)
    with pytest.raises(ValueError, match=r"unknown penalty 'cim_nope'; valid choices are"):
        sweep.make_cells(sweep.SweepSpec(env=["inverted_pendulum"], penalty=["cim_nope"]))


def test_a_label_runs_as_its_cim_variant_does():
    by_label = sweep.SweepSpec(env=["inverted_pendulum"], penalty=["cim_authors"])
    by_variant = sweep.SweepSpec(env=["inverted_pendulum"], penalty=["cim"], cim_variant="authors")
    cells = sweep.make_cells(by_label)
    assert cells == sweep.make_cells(by_variant)
    assert [(c.penalty, c.kernel) for c in cells] == [("cim_authors", "gaussian")]
    assert sweep.penalty_of(by_label, "cim_authors", "gaussian") == cim_variant("authors")


def test_a_registered_label_joins_the_sweep_with_its_defaults():
    register_label(Label("clip_tight", "clip", fields={"epsilon": 0.05}))
    try:
        assert not labels()["clip_tight"].entry  # an entry only where it says so
        assert "clip_tight" not in ENTRIES
        spec = sweep.SweepSpec(env=["inverted_pendulum"], penalty=["clip", "clip_tight"])
        cells = sweep.make_cells(spec)
        assert [c.penalty for c in cells] == ["clip", "clip_tight"]
        assert sweep.penalty_of(spec, "clip_tight", cells[1].kernel).epsilon == 0.05
        with pytest.raises(ValueError, match="already registered"):
            register_label(Label("clip_tight", "clip"))
    finally:
        unregister_label("clip_tight")
    assert "clip_tight" not in labels()


def test_a_label_of_an_untuned_or_unknown_penalty_is_no_entry():
    register_label(Label("cim_taylor_entry", "cim_taylor", entry=True))  # no tuning
    register_label(Label("later", "later"))  # its penalty is not registered (yet)
    try:
        table = labels()
        assert table["later"].tuning is None and not table["later"].entry
        from experiments.fair.plan import _entries

        assert "cim_taylor_entry" not in _entries() and "later" not in _entries()
    finally:
        unregister_label("cim_taylor_entry")
        unregister_label("later")


def test_labels_are_identifiers():
    with pytest.raises(ValueError, match="identifier"):
        Label("cim paper", "cim")


_NAME_TEST = re.compile(r"""(==|!=)\s*["'](cim|kl)\w*["']|startswith\(["']cim""")


def test_nothing_outside_the_penalty_modules_branches_on_a_penalty_name():
    # ``clip`` stays a name the comparison may test: it is the reference every entry meets.
    bad = []
    for top in ("cimppo_jax", "experiments"):
        for dirpath, _, files in os.walk(os.path.join(ROOT, top)):
            if os.path.normpath(dirpath).endswith(os.path.join("cimppo_jax", "penalties")):
                continue
            for name in files:
                if name.endswith(".py"):
                    path = os.path.join(dirpath, name)
                    with open(path) as f:
                        for i, line in enumerate(f, 1):
                            if _NAME_TEST.search(line):
                                bad.append(f"{os.path.relpath(path, ROOT)}:{i}: {line.strip()}")
    assert not bad, bad
