"""The sweep's results table (:func:`cimppo_jax.analysis.format_table`) shows no interval
that misleads: none under 3 seeds, none wider than the task's return range.

Found on a fresh run of the main job: 2 seeds of inverted_pendulum (returns 0..1000) printed
``kl 529.5 ± 5978.3``, a 95% t interval over 2 seeds.
"""

import csv
import json
import os

import numpy as np
import pytest

from cimppo_jax import analysis
from cimppo_jax.analysis import results

FIELDS = ["env", "penalty", "kernel", "seed", "update", "step", "episode_return", "eval_return"]


def _write_run(out, env, finals):
    """A run directory whose seeds of each penalty end at ``finals[penalty][seed]``."""
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "metrics.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for pen, values in finals.items():
            for seed, v in enumerate(values):
                for u in (1, 2):
                    w.writerow(
                        {
                            "env": env,
                            "penalty": pen,
                            "kernel": "gaussian",
                            "seed": seed,
                            "update": u,
                            "step": 100 * u,
                            "episode_return": v,
                            "eval_return": v,
                        }
                    )
    return [("brax", env, pen, "gaussian") for pen in finals]


def _entry(env, values):
    mean, half = analysis.mean_ci95(values)
    return {
        "env": env,
        "penalty": "clip",
        "kernel": "gaussian",
        "seeds": list(range(len(values))),
        "steps": 1000,
        "final_return_mean": mean,
        "final_return_ci95": half,
        "final_return_per_seed": list(values),
    }


def test_two_seeds_show_their_values_not_a_t_interval(tmp_path):
    cells = _write_run(
        tmp_path, "inverted_pendulum", {"clip": [1000.0, 1000.0], "kl": [1000.0, -50.0]}
    )
    summary, comparisons = analysis.summarize(str(tmp_path), cells, plots=False)
    table = analysis.format_table(summary, comparisons)
    assert "±" not in table  # the old table: "kl ... 475.0 ± 6670.8"
    assert "475.0 (seeds 1000.0, -50.0)" in table
    assert "1000.0 (seeds 1000.0, 1000.0)" in table
    assert "a comparison of penalties needs more seeds" in table
    # summary.json keeps its fields (the raw t half-width too) and adds what the table shows.
    saved = json.loads((tmp_path / "summary.json").read_text())
    kl = saved[1]
    assert kl["final_return_ci95"] == pytest.approx(6670.8, abs=0.1)
    assert kl["final_return_per_seed"] == [1000.0, -50.0]
    assert (kl["final_return_min"], kl["final_return_max"]) == (-50.0, 1000.0)
    assert kl["final_return_display"] == results.PER_SEED
    # A table formatted again from the saved JSON (nulls included) reads the same.
    assert analysis.format_table(saved, comparisons) == table


def test_one_seed_says_so():
    table = analysis.format_table([_entry("inverted_pendulum", [61.9])], {})
    assert "61.9 (1 seed)" in table and "±" not in table
    assert "needs more seeds" in table


def test_an_interval_wider_than_the_return_range_becomes_min_max():
    values = [1000.0, 1000.0, 0.0, 0.0, 1000.0]  # t half-width 680: 1,360 > 1,000 wide
    assert 2 * analysis.mean_ci95(values)[1] > 1000
    table = analysis.format_table([_entry("inverted_pendulum", values)], {})
    assert "600.0 [min 0.0, max 1000.0]" in table and "±" not in table
    assert "wider than the return range" in table
    assert "needs more seeds" not in table
    # The same seeds on a task with no known range: the rule on seed count only.
    wide = analysis.format_table([_entry("BipedalWalker-v3", values)], {})
    assert "600.0 ± 680.1" in wide and "[min" not in wide
    # A range given by the caller applies too.
    ranged = analysis.format_table(
        [_entry("BipedalWalker-v3", values)], {}, ranges={"BipedalWalker-v3": (-100, 300)}
    )
    assert "[min 0.0, max 1000.0]" in ranged


def test_enough_seeds_inside_the_range_keep_the_t_interval():
    values = [990.0, 1000.0, 995.0, 1000.0, 985.0]
    mean, half = analysis.mean_ci95(values)
    table = analysis.format_table([_entry("inverted_pendulum", values)], {})
    assert f"{mean:.1f} ± {half:.1f}" in table
    assert "needs more seeds" not in table and "[min" not in table
    # Pendulum's range is unbounded below: any width is inside it.
    pend = analysis.format_table([_entry("Pendulum-v1", [-1500.0, -150.0, -900.0])], {})
    assert "±" in pend


def test_missing_returns_are_n_a():
    entry = _entry("inverted_pendulum", [np.nan, np.nan])
    table = analysis.format_table([entry], {})
    assert table.splitlines()[-1].endswith("n/a")
    assert results.final_return_display([None, 3.0], float("nan")) == results.PER_SEED
    old = {k: v for k, v in _entry("inverted_pendulum", [1.0, 2.0, 3.0]).items()}
    del old["final_return_per_seed"]  # an older summary.json
    assert analysis.format_table([old], {}).splitlines()[-1].endswith("  2.0")
