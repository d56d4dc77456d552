"""``python -m experiments.sweep`` on a Gymnasium task: flags, files, resume."""

from __future__ import annotations

import csv
import json

import pytest

from experiments import sweep


def run(argv, capsys):
    code = sweep.main(argv)
    return code, capsys.readouterr().out


def test_gym_sweep_files_and_resume(tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = ["--env", "Pendulum-v0", "--penalty", "clip", "--seeds", "2", "--preset", "paper",
            "--total-steps", "448", "--chunk-updates", "7", "--out", str(out), "--no-progress",
            "--eval-episodes", "1", "--video"]  # fmt: skip
    code, text = run(argv, capsys)
    assert code == 0
    assert "'Pendulum-v0' is 'Pendulum-v1'" in text  # the one-line notice
    assert f"results in {out}" in text
    for name in ("config.json", "metrics.csv", "summary.json", "curves.png",
                 "curves_episodes.png", "videos/Pendulum-v1_clip_triangular.gif"):  # fmt: skip
        assert (out / name).exists(), name
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 14  # 2 seeds x 14 updates of 32 steps
    assert {r["kernel"] for r in rows} == {"triangular"}  # the paper's kernel for Pendulum
    assert {r["step"] for r in rows if r["update"] == "14"} == {"448"}
    assert [r["episodes"] for r in rows if r["seed"] == "1"][5:8] == ["0", "1", "1"]  # ends at 200
    summary = json.loads((out / "summary.json").read_text())
    assert [(s["env"], s["penalty"], s["steps"]) for s in summary] == [("Pendulum-v1", "clip", 448)]

    code, _ = run(argv + ["--resume"], capsys)  # already complete: nothing added
    assert code == 0
    with open(out / "metrics.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == len(rows)
    with pytest.raises(SystemExit):
        sweep.main([*argv[:-4], "--eval-episodes", "3", "--resume"])  # different settings


def test_gym_sweep_rejects_bad_flags(capsys):
    with pytest.raises(SystemExit):
        sweep.main(["--env", "Pendulum-v9", "--out", "unused"])
    assert "unknown env 'Pendulum-v9'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sweep.main(["--env", "Pendulum-v1", "--gym-vector", "threads"])
