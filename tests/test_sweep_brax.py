"""A tiny Brax sweep (one update, with its HTML replay) and ``python -m experiments.evaluate``
of its checkpoint."""

from __future__ import annotations

import base64
import json
import re
import zlib

import pytest

from cimppo_jax.brax.trainer import TrainConfig
from cimppo_jax.runs.configio import config_from_dict
from experiments import evaluate, sweep


@pytest.mark.slow  # the whole CLI on Brax, then evaluate: end to end
def test_brax_sweep_records_its_config_and_evaluates_from_it(tmp_path, capsys):
    out = tmp_path / "brax"
    argv = [
        "--env",
        "inverted_pendulum",
        "--penalty",
        "clip",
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
        "--actor-lr",
        "1e-3",
        "--no-progress",
        "--video",
        "--out",
        str(out),
    ]
    assert sweep.main(argv) == 0
    printed = capsys.readouterr().out
    (cell,) = json.loads((out / "config.json").read_text())["cells"]
    config = config_from_dict(TrainConfig, cell["config"])
    assert (config.num_envs, config.ppo.num_minibatches, config.num_updates) == (8, 2, 1)
    assert config.hparams.actor_lr == 1e-3 and config.hparams.critic_lr == 3e-4  # flag, preset
    replay = out / "videos" / f"{cell['name']}.html"
    said = re.search(rf"video: {re.escape(str(replay))} \(seed 0, .*, (\d+) steps", printed)
    steps = int(said[1])
    states = viewer_states(replay.read_text())
    assert len(states["x"]) == steps + 1 >= 2  # the reset state and one per env step
    assert len(states["x"][0]["pos"]) == len(states["x"][-1]["pos"]) >= 1  # every body
    assert states["x"][0] != states["x"][-1]  # it moved
    assert evaluate.main(["--out", str(out), "--episodes", "2"]) == 0
    assert "inverted_pendulum" in capsys.readouterr().out
    (result,) = json.loads((out / "evaluation.json").read_text())
    assert result["kind"] == "brax" and result["update"] == 1 and result["episodes"] == 2
    assert len(result["mean_return_per_seed"]) == 1 and result["mean_return"] > 0


def viewer_states(html: str) -> dict:
    """The trajectory in a ``brax.io.html`` page: its system JSON (base64 of zlib) holds
    ``states["x"]``, one entry of positions and rotations per frame."""
    encoded = re.search(r'var system = "([^"]+)"', html)[1]
    return json.loads(zlib.decompress(base64.b64decode(encoded)))["states"]


@pytest.mark.slow  # two whole Brax runs through the CLI, twice
@pytest.mark.parametrize(
    "flags, compiled",
    [
        # the penalties share one program: the first run compiles it, the second reuses it
        ((), ["MainThread"]),
        # a program each: the first run's in the main thread, the second's ahead of it
        (("--separate-programs",), ["MainThread", "compile-ahead"]),
    ],
)
def test_a_sweeps_second_run_compiles_once_or_ahead(tmp_path, caplog, flags, compiled):
    import csv
    import logging

    import jax

    argv = ["--env", "inverted_pendulum", "--penalty", "clip", "kl", "--seeds", "1"]
    argv += ["--num-envs", "8", "--unroll-length", "8", "--num-minibatches", "2"]
    argv += ["--total-steps", "128", "--num-eval-envs", "2", "--no-progress", *flags]
    jax.config.update("jax_log_compiles", True)
    try:
        with caplog.at_level(logging.WARNING):
            assert sweep.main([*argv, "--out", str(tmp_path / "out")]) == 0
    finally:
        jax.config.update("jax_log_compiles", False)
    chunks = [r.threadName for r in caplog.records if "Compiling jit(chunk)" in r.getMessage()]
    assert sorted(chunks) == compiled, chunks
    with open(tmp_path / "out" / "metrics.csv") as f:
        labels = {row["penalty"] for row in csv.DictReader(f)}
    assert labels == {"clip", "kl"}  # each run's rows under its own penalty
