"""What the command-line tools refuse before anything is written (each case a one-line
error, no ``--out`` created), found on a fresh-machine walk through the README."""

from __future__ import annotations

import json

import gymnasium as gym
import pytest

from cimppo_jax.gym import envs as gym_envs
from experiments import sweep
from experiments.fair import cli as fair_cli


def _refused(main, argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "\n".join(err)
    return err[-1]


def test_a_negative_budget_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["--env", "Pendulum-v1", "--total-steps", "-5", "--out", str(out)]
    line = _refused(sweep.main, argv, capsys)
    assert "--total-steps must be >= 1, got -5" in line
    assert not out.exists()
    argv[3] = "0"
    assert "got 0" in _refused(sweep.main, argv, capsys)


@pytest.mark.parametrize(
    "main, argv, flag",
    [
        (sweep.main, ["--env", "Pendulum-v1", "--alp", "0.5"], "--alp"),
        (sweep.main, ["--env", "Pendulum-v1", "--device", "2"], "--device"),
        (fair_cli.main, ["--task", "Pendulum-v1", "--report-on"], "--report-on"),
    ],
)
def test_a_flag_prefix_is_not_another_flag(tmp_path, capsys, main, argv, flag):
    line = _refused(main, [*argv, "--out", str(tmp_path / "run")], capsys)
    assert f"unrecognized arguments: {flag}" in line
    assert not (tmp_path / "run").exists()


def test_every_script_parser_refuses_prefixes():
    import ast
    import pathlib

    root = pathlib.Path(sweep.__file__).parent.parent  # experiments/
    calls = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "ArgumentParser":
                abbrev = [k.value for k in node.keywords if k.arg == "allow_abbrev"]
                calls.append((path.name, [getattr(v, "value", None) for v in abbrev]))
    assert len(calls) >= 7
    assert all(a == [False] for _, a in calls), calls


def test_an_env_with_a_missing_extra_is_one_line(tmp_path, capsys, monkeypatch):
    """Gymnasium's MuJoCo tasks import imageio when made: without it, name it and the fix."""

    def make(*args, **kwargs):
        raise ModuleNotFoundError("No module named 'imageio'", name="imageio")

    monkeypatch.setattr(gym, "make", make)
    with pytest.raises(ValueError, match=r"'imageio' is not installed.*gymnasium\[mujoco\]"):
        gym_envs.make_env("HalfCheetah-v5")
    out = tmp_path / "run"
    line = _refused(sweep.main, ["--env", "HalfCheetah-v5", "--out", str(out)], capsys)
    assert "HalfCheetah-v5" in line and "pip install 'gymnasium[mujoco]'" in line
    assert not out.exists()


def test_report_only_on_a_sweep_directory_says_what_it_is(tmp_path, capsys):
    (tmp_path / "config.json").write_text(json.dumps({"args": {}, "cells": []}))
    line = _refused(fair_cli.main, ["--out", str(tmp_path), "--report-only"], capsys)
    assert "not a fair comparison's directory" in line and "a sweep's directory" in line


def test_a_brax_env_that_cannot_load_stops_the_sweep_before_out(tmp_path, capsys, monkeypatch):
    from cimppo_jax.brax import trainer as brax_trainer

    def broken(*args):
        raise AttributeError("'MjModel' object has no attribute 'geom_solmix'")

    monkeypatch.setattr(brax_trainer, "make_env", broken)
    out = tmp_path / "run"
    argv = ["--env", "inverted_pendulum", "--brax-backend", "generalized", "--out", str(out)]
    line = _refused(sweep.main, argv, capsys)
    assert "cannot build Brax env 'inverted_pendulum' on backend 'generalized'" in line
    assert "mujoco" in line and "geom_solmix" in line
    assert not out.exists()
