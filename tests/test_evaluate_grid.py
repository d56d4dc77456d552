"""``python -m experiments.evaluate`` of grid sweeps: each run is rebuilt with its recorded
grid, so that its checkpoint of points x seeds rows restores, and reported per point."""

from __future__ import annotations

import json

import pytest

from experiments import evaluate, sweep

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
    "64",
    "--num-eval-envs",
    "2",
    "--alpha",
    "0.1",
    "3",
    "--no-progress",
]
GYM = [
    "--env",
    "Pendulum-v1",
    "--penalty",
    "clip",
    "--seeds",
    "2",
    "--preset",
    "paper",
    "--total-steps",
    "32",
    "--eval-episodes",
    "1",
    "--epsilon",
    "0.1",
    "0.3",
    "--no-progress",
]


@pytest.mark.parametrize(
    "argv, field, values, seeds",
    [(BRAX, "alpha", [0.1, 3.0], [0]), (GYM, "epsilon", [0.1, 0.3], [0, 1])],
    ids=["brax", "gym"],
)
def test_a_grid_run_restores_and_is_reported_per_point(
    tmp_path, capsys, argv, field, values, seeds
):
    out = tmp_path / "sweep"
    assert sweep.main([*argv, "--out", str(out)]) == 0
    (cell,) = json.loads((out / "config.json").read_text())["cells"]
    assert cell["grid"] == {field: values}
    capsys.readouterr()
    assert evaluate.main(["--out", str(out), "--episodes", "1"]) == 0
    printed = capsys.readouterr().out
    for v in values:  # a line per point
        assert sum(f"{field}={v:g} step" in line for line in printed.splitlines()) == 1
    (result,) = json.loads((out / "evaluation.json").read_text())
    assert result["update"] == 1 and result["seeds"] == seeds
    assert len(result["mean_return_per_seed"]) == len(values) * len(seeds)  # every row
    assert [p["grid_point"] for p in result["points"]] == [{field: v} for v in values]
    for i, p in enumerate(result["points"]):  # rows are point-major
        rows = result["mean_return_per_seed"][i * len(seeds) : (i + 1) * len(seeds)]
        assert p["mean_return_per_seed"] == rows
        assert p["mean_return"] == pytest.approx(sum(rows) / len(rows))
