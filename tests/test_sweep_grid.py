"""``python -m experiments.sweep`` with several values on hyper-parameter flags: a grid that
every run trains in one program (Brax and Gymnasium), with a table row per point; and
``python -m experiments.evaluate`` of those sweeps, each run rebuilt with its recorded grid
(so that its checkpoint of points x seeds rows restores) and reported per point."""

from __future__ import annotations

import json

import pytest

from cimppo_jax.analysis import read_rows
from cimppo_jax.brax import runner
from experiments import evaluate, sweep

ALPHAS = [0.1, 1.0, 10.0]
BRAX = [
    "--env",
    "inverted_pendulum",
    "--penalty",
    "cim",
    "--seeds",
    "1",
    "--num-envs",
    "8",
    "--unroll-length",
    "8",
    "--num-minibatches",
    "2",
    "--total-steps",
    "128",
    "--chunk-updates",
    "2",
    "--num-eval-envs",
    "2",
    "--no-progress",
]
GYM = [
    "--env",
    "Pendulum-v1",
    "--seeds",
    "2",
    "--preset",
    "paper",
    "--total-steps",
    "64",
    "--eval-episodes",
    "1",
    "--no-progress",
]


def _args(argv):
    args = sweep.parse_spec(argv)
    return args


def _check_evaluation(out, capsys, field, values, seeds, update, cells):
    capsys.readouterr()
    assert evaluate.main(["--out", str(out), "--episodes", "1"]) == 0
    printed = capsys.readouterr().out
    results = json.loads((out / "evaluation.json").read_text())
    assert len(results) == cells
    for v in values:  # a line per point and cell
        assert sum(f"{field}={v:g} step" in line for line in printed.splitlines()) == cells
    for result in results:
        assert result["update"] == update and result["seeds"] == seeds
        assert len(result["mean_return_per_seed"]) == len(values) * len(seeds)  # every row
        assert [p["grid_point"] for p in result["points"]] == [{field: v} for v in values]
        for i, p in enumerate(result["points"]):  # rows are point-major
            rows = result["mean_return_per_seed"][i * len(seeds) : (i + 1) * len(seeds)]
            assert p["mean_return_per_seed"] == rows
            assert p["mean_return"] == pytest.approx(sum(rows) / len(rows))


def test_several_values_make_a_grid_recorded_in_every_cell():
    args = _args([*BRAX, "--alpha", "0.1", "1", "10", "--actor-lr", "1e-3", "--epsilon", "0.1"])
    runs = sweep.plan(args)
    configs, records = [r.config for r in runs], sweep.records_of(runs)
    assert sweep.grid_of(args) == {"alpha": ALPHAS}
    assert args.hparams["actor_lr"] == 1e-3 and args.hparams["alpha"] == ALPHAS  # one: a number
    (record,) = records
    assert record["grid"] == {"alpha": ALPHAS}
    assert record["grid_points"] == [{"alpha": a} for a in ALPHAS]
    hp = configs[0].hparams
    assert (hp.actor_lr, hp.penalty.epsilon) == (1e-3, 0.1)  # single values set the config
    # Two flags: their Cartesian product, the first flag slowest.
    two = _args([*BRAX, "--alpha", "0.1", "1", "--epsilon", "0.1", "0.2"])
    sweep.plan(two)
    assert sweep.grid_of(two) == {"alpha": [0.1, 1.0], "epsilon": [0.1, 0.2]}


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--alpha", "0.1", "-1"], "--alpha -1: alpha must be >= 0"),
        (["--gamma", "0.9", "2"], "--gamma 2: gamma must be < 1"),
        (["--alpha", "1", "1"], "--alpha lists 1 more than once"),
    ],
)
def test_a_bad_grid_value_is_one_line_before_out_exists(tmp_path, capsys, flags, message):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as e:
        sweep.main([*BRAX, *flags, "--out", str(out)])
    assert e.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert message in last
    assert not out.exists()


@pytest.mark.slow  # the whole CLI on Brax; the Gymnasium grid sweep below runs by default
def test_a_brax_grid_sweep_has_rows_and_summary_entries_per_point(tmp_path, capsys):
    out = tmp_path / "brax"
    before = set(runner._PROGRAMS)
    assert sweep.main([*BRAX, "--alpha", *map(str, ALPHAS), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "x 3 grid points" in text
    for a in ALPHAS:  # a table row per point, labelled by it
        assert any(f"alpha={a:g}" in line and "cim" in line for line in text.splitlines())
    rows = read_rows(out)
    assert [float(r["alpha"]) for r in rows if r["update"] == "2"] == ALPHAS
    assert len(rows) == 3 * 2  # 3 points x 1 seed x 2 updates
    # One program for all points and seeds, compiled once.
    (key,) = set(runner._PROGRAMS) - before
    assert key[1:] == (3, key[2], "envs", True)  # 3 rows (points x seeds), stacked hparams
    init, chunk_of, _ = runner._PROGRAMS[key]
    assert init._cache_size() == 1 and chunk_of(2)._cache_size() == 1
    summary = json.loads((out / "summary.json").read_text())
    assert [s["grid_point"] for s in summary] == [{"alpha": a} for a in ALPHAS]
    assert all(s["seeds"] == [0] and s["steps"] == 128 for s in summary)
    record = json.loads((out / "config.json").read_text())
    assert record["grid"]["points"] == [{"alpha": a} for a in ALPHAS]
    assert record["cells"][0]["grid_points"] == record["grid"]["points"]
    _check_evaluation(out, capsys, "alpha", ALPHAS, [0], update=2, cells=1)


def test_a_gym_grid_sweep_compares_penalties_point_by_point(tmp_path, capsys):
    out = tmp_path / "gym"
    argv = [*GYM, "--penalty", "clip", "kl", "--epsilon", "0.1", "0.3", "--out", str(out)]
    assert sweep.main(argv) == 0
    text = capsys.readouterr().out
    rows = read_rows(out)
    last = [(r["penalty"], float(r["epsilon"]), int(r["seed"])) for r in rows if r["update"] == "2"]
    assert last == [(p, e, s) for p in ("clip", "kl") for e in (0.1, 0.3) for s in (0, 1)]
    summary = json.loads((out / "summary.json").read_text())
    assert [(s["penalty"], s["grid_point"]) for s in summary] == [
        (p, {"epsilon": e}) for p in ("clip", "kl") for e in (0.1, 0.3)
    ]
    assert all(s["seeds"] == [0, 1] for s in summary)
    # The penalties of the task are compared at each point, not across points.
    tasks = {s["task_comparison"]["sentence"].split(":")[0] for s in summary}
    assert tasks == {"Pendulum-v1 [epsilon=0.1]", "Pendulum-v1 [epsilon=0.3]"}
    for e in ("epsilon=0.1", "epsilon=0.3"):
        assert sum(e in line for line in text.splitlines()) >= 2  # two table rows, a sentence
    # A resume under another grid is refused before anything runs.
    with pytest.raises(SystemExit):
        sweep.main([*argv[:-2], "--epsilon", "0.1", "0.2", "--out", str(out), "--resume"])
    assert "grid" in capsys.readouterr().err
    _check_evaluation(out, capsys, "epsilon", [0.1, 0.3], [0, 1], update=2, cells=2)
