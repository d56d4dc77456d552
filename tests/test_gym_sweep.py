"""``python -m experiments.sweep`` on a Gymnasium task: flags, files, resume; and
``python -m experiments.evaluate`` rebuilding its runs from config.json."""

from __future__ import annotations

import contextlib
import csv
import io
import json

import pytest

from cimppo_jax import compat
from cimppo_jax.gym.trainer import GymTrainConfig
from cimppo_jax.runs.configio import config_from_dict
from experiments import evaluate, evaluate_gym, sweep

ARGV = [
    "--env",
    "Pendulum-v0",
    "--penalty",
    "clip",
    "--seeds",
    "2",
    "--preset",
    "paper",
    "--total-steps",
    "448",
    "--chunk-updates",
    "7",
    "--no-progress",
    "--eval-episodes",
    "1",
    "--video",
]


def run(argv, capsys):
    code = sweep.main(argv)
    return code, capsys.readouterr().out


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """One tiny sweep (2 seeds x 14 updates of Pendulum), shared by the tests below."""
    out = tmp_path_factory.mktemp("gym") / "sweep"
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        code = sweep.main([*ARGV, "--out", str(out)])
    assert code == 0
    return out, text.getvalue()


def test_gym_sweep_files_and_resume(swept, capsys):
    out, text = swept
    argv = [*ARGV, "--out", str(out)]
    assert "'Pendulum-v0' is 'Pendulum-v1'" in text  # the one-line notice
    assert f"results in {out}" in text
    for name in (
        "config.json",
        "metrics.csv",
        "summary.json",
        "curves.png",
        "curves_episodes.png",
        "videos/Pendulum-v1_clip_triangular.gif",
    ):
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
    with pytest.raises(SystemExit) as e:
        # Different settings: 3 evaluation episodes instead of 1.
        sweep.main([*ARGV[:-3], "--eval-episodes", "3", "--out", str(out), "--resume"])
    assert e.value.code == 2
    assert "config.num_eval_episodes: was 1, now 3" in capsys.readouterr().err


def test_config_json_holds_the_resolved_config_of_the_run(swept):
    out, _ = swept
    record = json.loads((out / "config.json").read_text())
    assert record["args"]["env"] == ["Pendulum-v0"]  # as asked
    (cell,) = record["cells"]  # as run
    assert cell["name"] == "Pendulum-v1_clip_triangular" and cell["seeds"] == [0, 1]
    config = config_from_dict(GymTrainConfig, cell["config"])
    args = sweep.parse_spec(ARGV)
    assert config == sweep.cell_config(args, ("gym", "Pendulum-v1", "clip", "triangular"))
    assert config.num_eval_episodes == 1 and config.hparams.gamma == 0.9
    assert record["versions"] == compat.versions()
    assert {"jax", "jaxlib", "flax", "optax", "brax", "mujoco", "mujoco-mjx"} <= set(
        record["versions"]
    ) and {"gymnasium", "orbax-checkpoint"} <= set(record["versions"])


def test_gym_sweep_rejects_bad_flags(capsys):
    with pytest.raises(SystemExit):
        sweep.main(["--env", "Pendulum-v9", "--out", "unused"])
    assert "unknown env 'Pendulum-v9'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sweep.main(["--env", "Pendulum-v1", "--gym-vector", "threads"])


def test_evaluate_rebuilds_the_runs_from_config_json(swept, capsys):
    out, _ = swept
    path = out / "evaluation.json"
    assert evaluate_gym.main(["--out", str(out), "--env", "Pendulum-v0", "--episodes", "2"]) == 0
    (result,) = json.loads(path.read_text())
    assert result["name"] == "Pendulum-v1_clip_triangular" and result["update"] == 14
    assert len(result["returns"]) == 2 and len(result["returns"][0]) == 2
    assert len(result["mean_return_per_seed"]) == 2 and result["step"] == 448
    before = path.read_text()
    for flags, message in (
        (["--penalty", "kl"], "unknown penalty 'kl' among these runs; valid choices are ['clip']"),
        (["--env", "LunarLander-v3"], "unknown env 'LunarLander-v3'"),
        (["--episodes", "0"], "--episodes must be >= 1"),
    ):
        with pytest.raises(SystemExit) as e:
            evaluate.main(["--out", str(out), *flags])
        assert e.value.code == 2
        assert message in capsys.readouterr().err
        assert path.read_text() == before  # nothing written


def test_evaluate_refuses_a_run_it_cannot_evaluate(swept, tmp_path, capsys):
    out, _ = swept
    record = json.loads((out / "config.json").read_text())
    (tmp_path / "config.json").write_text(json.dumps(record))  # the runs, no checkpoints
    with pytest.raises(SystemExit) as e:
        evaluate.main(["--out", str(tmp_path)])
    assert e.value.code == 2
    assert "no policy of ['Pendulum-v1_clip_triangular']" in capsys.readouterr().err
    del record["cells"]  # a record of an older sweep
    (tmp_path / "config.json").write_text(json.dumps(record))
    with pytest.raises(SystemExit):
        evaluate.main(["--out", str(tmp_path)])
    assert "with --resume to record them" in capsys.readouterr().err
    assert not (tmp_path / "evaluation.json").exists()
