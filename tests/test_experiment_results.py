"""Results bookkeeping (:mod:`cimppo_jax.analysis`): statistics, comparisons, merged split
runs, plots; and the split runs of ``experiments.gym_targets``.

These run on synthetic ``metrics.csv`` rows (no training), so every number is known.
"""

import csv
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from cimppo_jax import analysis
from cimppo_jax.analysis import plots, stats
from experiments import gym_targets

FIELDS = [
    "env",
    "penalty",
    "kernel",
    "seed",
    "update",
    "step",
    "episodes",
    "episode_return",
    "eval_return",
]
ENV = "BipedalWalker-v3"


def _rows(penalty, kernel, updates, eval_every, value, seeds=3, steps_per_update=100):
    """Rows whose return is ``value(seed, update)``, evaluated every ``eval_every`` updates."""
    rows = []
    for seed in range(seeds):
        for u in range(1, updates + 1):
            v = value(seed, u)
            rows.append(
                {
                    "env": ENV,
                    "penalty": penalty,
                    "kernel": kernel,
                    "seed": str(seed),
                    "update": str(u),
                    "step": str(u * steps_per_update),
                    "episodes": str(3 * u + seed),
                    "episode_return": str(v),
                    "eval_return": str(v) if u % eval_every == 0 else "",
                }
            )
    return rows


def _write(out, rows, args=None, fields=FIELDS):
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "metrics.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    if args is not None:
        with open(os.path.join(out, "config.json"), "w") as f:
            json.dump({"args": args}, f)


def test_mean_ci95_matches_the_t_interval():
    mean, half = stats.mean_ci95([1.0, 2.0, 3.0, float("nan")])
    assert mean == 2.0
    assert half == pytest.approx(4.302652729911275 * 1.0 / math.sqrt(3))  # t(0.975, 2)
    assert math.isnan(stats.mean_ci95([5.0])[1])


def test_compare_penalties_orders_and_flags_significance():
    c = stats.compare_penalties({"clip": [10, 11, 12], "kl": [0, 1, 2], "cim": [20, 21, 22]})
    assert c["ranking"] == ["cim", "clip", "kl"]
    assert c["ordering_holds_means"] and c["ordering_significant"]
    # Bare sequences (seeds unknown): Welch t, se = sqrt(1/3 + 1/3), df = 4.
    half = 2.7764451051977987 * math.sqrt(2 / 3)  # t(0.975, 4)
    assert c["differences"]["clip-kl"] == pytest.approx([10 - half, 10 + half])
    assert c["tests"]["clip-kl"]["method"] == "Welch t" and c["verdict"] == "holds"
    c = stats.compare_penalties({"clip": [10, 11, 12], "kl": [0, 1, 2], "cim": [0, 1, 2]})
    assert not c["ordering_holds_means"] and c["verdict"] == "does not hold"
    sentence = stats.describe_comparison(ENV, c)
    assert "decided (95% interval excludes 0, Holm over 3 tests): clip > kl" in sentence
    assert "not decided: kl vs cim (interval contains 0)" in sentence
    assert sentence.endswith("the paper's CIM >= Clip > KL does not hold.")


def test_common_eval_step_is_the_budget_every_seed_reached():
    rows = _rows("clip", "biweight", 20, 5, lambda s, u: u) + _rows(
        "kl", "biweight", 12, 5, lambda s, u: u
    )
    assert analysis.common_eval_step(rows) == 1000  # kl's last evaluation: update 10
    assert analysis.common_eval_step(_rows("cim", "biweight", 4, 5, lambda s, u: u)) is None


def test_summary_compares_penalties_at_their_common_budget(tmp_path):
    # clip ran 20 updates and keeps improving; kl stopped at 12. Compared at update 20,
    # clip (20) would beat kl (12); at the common budget (update 10) they tie below cim.
    rows = (
        _rows("clip", "biweight", 20, 5, lambda s, u: u + s)
        + _rows("kl", "biweight", 12, 5, lambda s, u: u + s)
        + _rows("cim", "biweight", 20, 5, lambda s, u: 2 * u + s)
    )
    _write(tmp_path, rows)
    cells = [("gym", ENV, p, "biweight") for p in ("clip", "kl", "cim")]
    summary, comparisons = analysis.summarize(str(tmp_path), cells)
    by_pen = {s["penalty"]: s for s in summary}
    assert by_pen["clip"]["final_return_mean"] == 21.0  # its own last evaluation
    assert by_pen["clip"]["final_return_step"] == 2000
    assert by_pen["kl"]["final_return_step"] == 1000 and by_pen["kl"]["steps"] == 1200
    comp = comparisons[ENV]
    assert comp["step"] == 1000
    means = {p: v["mean"] for p, v in comp["penalties"].items()}
    assert means == {"clip": 11.0, "kl": 11.0, "cim": 21.0}
    assert "compared at 1,000 steps" in comp["sentence"]
    assert json.load(open(tmp_path / "summary.json"))[0]["task_comparison"]["step"] == 1000
    # Across tasks too, at the common budget: cim (20..22) beats clip (10..12) on every
    # seed there, though clip's own last evaluations (20..22) tie with it.
    claim = _strict((tmp_path / "claim.json").read_text())
    assert claim["tasks"] == [ENV] and claim["normalisation"][ENV]["source"] == "table"
    assert claim["probability_of_improvement"]["cim>clip"]["estimate"] == 1.0
    assert claim["iqm"]["clip"]["estimate"] == pytest.approx((11 + 100) / 400)
    assert analysis.format_table(summary, comparisons).endswith(claim["sentence"])
    assert (tmp_path / "curves.png").stat().st_size > 0
    assert (tmp_path / "curves_episodes.png").stat().st_size > 0


def test_merge_split_runs_into_one_comparison(tmp_path, capsys):
    args = {"env": [ENV], "preset": "tuned", "seeds": 3, "total_steps": None}
    for pen, slope in (("clip", 1), ("kl", 3), ("cim", 2)):
        _write(
            tmp_path / f"bipedal-{pen}",
            _rows(pen, "biweight", 10, 5, lambda s, u, k=slope: k * u + s),
            {**args, "penalty": [pen]},
        )
    out = gym_targets.merge_split(str(tmp_path), "bipedal")
    assert out == str(tmp_path / "bipedal-merged")
    merged = analysis.read_rows(out)
    assert len(merged) == 3 * 3 * 10
    rows = gym_targets.check(str(tmp_path))
    assert [(r["task"], r["penalty"], r["mean"]) for r in rows] == [
        ("bipedal", "clip", 11.0),
        ("bipedal", "kl", 31.0),
        ("bipedal", "cim", 21.0),
    ]
    assert all(r["met"] is False for r in rows)  # below 250
    assert "kl > cim > clip" in rows[0]["comparison"]
    assert gym_targets.merge_split(str(tmp_path), "hardcore") is None


def test_merge_refuses_split_runs_with_other_settings(tmp_path):
    args = {"env": [ENV], "preset": "tuned", "seeds": 3}
    _write(
        tmp_path / "bipedal-clip",
        _rows("clip", "biweight", 5, 5, lambda s, u: u),
        {**args, "penalty": ["clip"]},
    )
    _write(
        tmp_path / "bipedal-kl",
        _rows("kl", "biweight", 5, 5, lambda s, u: u),
        {**args, "penalty": ["kl"], "seeds": 5},
    )
    with pytest.raises(ValueError, match=r"differ in \['seeds'\]"):
        gym_targets.merge_split(str(tmp_path), "bipedal")


def test_gym_targets_split_penalty_has_its_own_out_dir(tmp_path):
    args = gym_targets.argparse.Namespace(
        penalty="kl",
        root=str(tmp_path),
        seeds=5,
        total_steps=None,
        gym_vector="sync",
        no_progress=True,
    )
    spec, out = gym_targets.sweep_spec("bipedal", args)
    assert out == spec.out == os.path.join(str(tmp_path), "bipedal-kl")
    assert spec.penalty == ["kl"] and not spec.resume and spec.seeds == 5
    # The authors' variant is a split of its own: the sweep's cim with --cim-variant.
    args.penalty = "cim_authors"
    spec, out = gym_targets.sweep_spec("paper", args)
    assert out == os.path.join(str(tmp_path), "paper-cim_authors")
    assert spec.penalty == ["cim"] and spec.cim_variant == "authors" and spec.preset == "paper"
    argv = spec.to_argv()
    assert argv[argv.index("--cim-variant") + 1] == "authors"


def test_merge_split_runs_with_the_authors_variant(tmp_path):
    args = {"env": [ENV], "preset": "paper", "seeds": 3, "total_steps": None}
    for pen, kern, variant, slope in (
        ("clip", "biweight", "paper", 1),
        ("cim", "biweight", "paper", 2),
        ("cim_authors", "gaussian", "authors", 3),
    ):
        _write(
            tmp_path / f"paper-{pen}",
            _rows(pen, kern, 10, 5, lambda s, u, k=slope: k * u + s),
            {**args, "penalty": [pen if variant == "paper" else "cim"], "cim_variant": variant},
        )
    # KL-only columns (``kl_after_update``) in one source: the merge keeps them.
    kl_rows = [
        {**r, "kl_after_update": 0.5} for r in _rows("kl", "biweight", 10, 5, lambda s, u: u)
    ]
    kl_args = {**args, "penalty": ["kl"], "cim_variant": "paper"}
    _write(tmp_path / "paper-kl", kl_rows, kl_args, fields=[*FIELDS, "kl_after_update"])
    out = gym_targets.merge_split(str(tmp_path), "paper")
    merged = analysis.read_rows(out)
    assert {r["kl_after_update"] for r in merged if r["penalty"] == "kl"} == {"0.5"}
    assert {r["kl_after_update"] for r in merged if r["penalty"] != "kl"} == {""}
    rows = gym_targets.check(str(tmp_path))
    assert [(r["penalty"], r["kernel"], r["mean"]) for r in rows] == [
        ("clip", "biweight", 11.0),
        ("kl", "biweight", 10.0),
        ("cim", "biweight", 21.0),
        ("cim_authors", "gaussian", 31.0),
    ]
    gym_targets.print_rows(rows)


def test_curves_on_a_common_grid_and_an_empty_figure(tmp_path):
    rows = _rows("clip", "biweight", 10, 5, lambda s, u: float(u))
    curves = plots.grid_curves(rows, x="episodes", points=50)
    grid, mat = curves[(ENV, "clip", "biweight")]
    assert mat.shape == (3, 50)
    assert grid[0] == 5 and grid[-1] == 30  # from the latest first to the earliest last
    assert np.all(np.diff(mat, axis=1) >= -1e-9)  # smoothing keeps a rising curve rising
    path = plots.draw_curves({}, str(tmp_path / "empty.png"))
    assert os.path.getsize(path) > 0
    with pytest.raises(ValueError, match="episodes"):
        plots.seed_curves(rows, x="episodes")


def test_a_penalty_not_evaluated_yet_is_left_out_of_the_comparison(tmp_path):
    rows = (
        _rows("clip", "biweight", 10, 5, lambda s, u: u + s)
        + _rows("kl", "biweight", 10, 5, lambda s, u: 2 * u + s)
        + _rows("cim", "biweight", 3, 5, lambda s, u: 100.0)
    )
    _write(tmp_path, rows)
    cells = [("gym", ENV, p, "biweight") for p in ("clip", "kl", "cim")]
    summary, comparisons = analysis.summarize(str(tmp_path), cells)
    assert math.isnan(summary[2]["final_return_mean"])  # cim: no evaluation yet
    comp = comparisons[ENV]
    assert set(comp["penalties"]) == {"clip", "kl"} and comp["ordering_holds_means"] is None
    # The same seeds, kl - clip = 10 on each: paired, a zero-width interval at 10.
    assert comp["tests"]["clip-kl"]["method"] == "paired t"
    assert comp["tests"]["clip-kl"]["ci95"] == [-10.0, -10.0]
    assert comp["sentence"] == (
        f"{ENV}: ranking by mean final return kl > clip; decided (95% interval excludes 0, "
        "Holm over 2 tests): kl > clip (paired t); the paper's claim is not tested "
        "(not all three penalties ran)."
    )


def _strict(text):
    def refuse(name):
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_summary_json_is_strict_and_targets_read_its_nulls(tmp_path):
    rows = _rows("clip", "biweight", 10, 5, lambda s, u: u + s, seeds=1) + _rows(
        "cim", "biweight", 3, 5, lambda s, u: 100.0, seeds=1
    )
    _write(tmp_path / "bipedal", rows)
    cells = [("gym", ENV, p, "biweight") for p in ("clip", "cim")]
    summary, _ = analysis.summarize(str(tmp_path / "bipedal"), cells)
    assert math.isnan(summary[0]["final_return_ci95"])  # one seed: no interval
    saved = _strict((tmp_path / "bipedal" / "summary.json").read_text())
    assert saved[0]["final_return_ci95"] is None and saved[1]["final_return_mean"] is None
    assert saved[0]["final_return_mean"] == 10.0
    rows = gym_targets.check(str(tmp_path))
    assert [(r["penalty"], r["met"]) for r in rows] == [("clip", False), ("cim", False)]
    assert math.isnan(rows[1]["mean"])
    gym_targets.print_rows(rows)  # formats the missing numbers


def test_episode_curves_only_for_gymnasium_cells(tmp_path):
    rows = _rows("clip", "biweight", 10, 5, lambda s, u: float(u))
    _write(tmp_path, rows)
    analysis.summarize(str(tmp_path), [("brax", ENV, "clip", "biweight")])
    assert (tmp_path / "curves.png").exists()
    assert not (tmp_path / "curves_episodes.png").exists()


def test_analysis_imports_neither_the_gymnasium_registry_nor_the_scripts():
    code = (
        "import sys, cimppo_jax.analysis; "
        "bad = [m for m in sys.modules if m.startswith(('cimppo_jax.gym', 'experiments'))]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=root,
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=root),
    )
    assert done.returncode == 0, done.stdout + done.stderr
