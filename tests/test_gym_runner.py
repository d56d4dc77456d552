"""Gymnasium runner: rows, checkpoints, Ctrl-C, SIGTERM and a killed run resumed exactly."""

from __future__ import annotations

import csv
import os
import signal

import numpy as np
import pytest

from cimppo_jax.gym.runner import GymBackend, run_gym
from cimppo_jax.gym.trainer import GymTrainConfig, GymTrainer
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.runs.loop import RunOptions, run_loop

# The same static settings as test_gym_trainer's fixture, so the compiled programs are shared.
CONFIG = GymTrainConfig(
    env="Pendulum-v1",
    num_envs=2,
    unroll_length=32,
    total_steps=5 * 64,
    max_episode_steps=50,
    num_eval_episodes=1,
    ppo=PPOConfig(
        num_epochs=2,
        num_minibatches=4,
        normalize_reward=True,
        network=NetworkConfig(actor_widths=(16,), critic_widths=(16,)),
    ),
    hparams=Hyperparams(
        actor_lr=1e-3,
        critic_lr=1e-3,
        gamma=0.9,
        penalty=PenaltyConfig(penalty="cim", kernel="triangular"),
    ),
)
SEEDS = [0, 1]
OPTIONS = RunOptions(chunk_updates=1, checkpoint_every=2, eval_every=0, progress=False)


def rows_of(out_dir):
    with open(out_dir / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def updates_per_seed(rows):
    return {s: [int(r["update"]) for r in rows if int(r["seed"]) == s] for s in SEEDS}


def fail_at(monkeypatch, update, exc):
    original = GymTrainer.train_step

    def train_step(self, state):
        if self.num_updates_done(state) == update:
            raise exc
        return original(self, state)

    monkeypatch.setattr(GymTrainer, "train_step", train_step)


def test_complete_run(tmp_path):
    result = run_gym(CONFIG, SEEDS, out_dir=tmp_path, options=OPTIONS)
    assert result.complete and result.updates_done == 5
    rows = rows_of(tmp_path)
    assert updates_per_seed(rows) == {0: [1, 2, 3, 4, 5], 1: [1, 2, 3, 4, 5]}
    assert [int(r["step"]) for r in rows if r["seed"] == "0"] == [64, 128, 192, 256, 320]
    episodes = [int(r["episodes"]) for r in rows if r["seed"] == "0"]
    assert episodes == [0, 2, 2, 4, 6]  # 50-step episodes, 2 envs, 32 steps per env per update
    assert rows[-1]["eval_return"] != ""  # evaluated at the end
    assert rows[0]["env"] == "Pendulum-v1" and rows[0]["penalty"] == "cim"
    with pytest.raises(FileExistsError, match="resume"):
        run_gym(CONFIG, SEEDS, out_dir=tmp_path, options=OPTIONS)


def test_killed_run_resumes_without_gaps_or_duplicates(tmp_path, monkeypatch):
    # A crash during update 4: rows 1-3 are on disk, the last checkpoint is at update 2.
    fail_at(monkeypatch, 3, RuntimeError("killed"))
    with pytest.raises(RuntimeError, match="killed"):
        run_gym(CONFIG, SEEDS, out_dir=tmp_path, options=OPTIONS)
    assert updates_per_seed(rows_of(tmp_path))[0] == [1, 2, 3]
    monkeypatch.undo()
    result = run_gym(CONFIG, SEEDS, out_dir=tmp_path, options=OPTIONS, resume=True)
    assert result.complete
    assert np.asarray(result.state.learner.num_updates).tolist() == [5, 5]
    assert updates_per_seed(rows_of(tmp_path)) == {0: [1, 2, 3, 4, 5], 1: [1, 2, 3, 4, 5]}


def test_ctrl_c_checkpoints_then_resumes(tmp_path, monkeypatch):
    fail_at(monkeypatch, 3, KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        run_gym(CONFIG, SEEDS, out_dir=tmp_path, options=OPTIONS)
    monkeypatch.undo()
    assert updates_per_seed(rows_of(tmp_path))[1] == [1, 2, 3]
    result = run_gym(CONFIG, SEEDS, out_dir=tmp_path, options=OPTIONS, resume=True)
    rows = rows_of(tmp_path)
    assert updates_per_seed(rows) == {0: [1, 2, 3, 4, 5], 1: [1, 2, 3, 4, 5]}
    # the checkpoint at update 3 held the episode counter: it carries on across the resume
    episodes = [int(r["episodes"]) for r in rows if r["seed"] == "0"]
    assert episodes[:3] == [0, 2, 2] and episodes[3] >= 2 and result.complete


def test_sigterm_checkpoints_like_ctrl_c(tmp_path, monkeypatch):
    original = GymTrainer.train_step

    def train_step(self, state):
        if self.num_updates_done(state) == 3:
            os.kill(os.getpid(), signal.SIGTERM)  # what a scheduler or `kill` sends
        return original(self, state)

    before = signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr(GymTrainer, "train_step", train_step)
    with pytest.raises(KeyboardInterrupt):
        run_gym(CONFIG, SEEDS, out_dir=tmp_path, options=OPTIONS)
    monkeypatch.undo()
    assert signal.getsignal(signal.SIGTERM) is before  # the loop's handler is removed
    assert updates_per_seed(rows_of(tmp_path))[0] == [1, 2, 3]
    result = run_gym(CONFIG, SEEDS, out_dir=tmp_path, options=OPTIONS, resume=True)
    assert result.complete
    assert updates_per_seed(rows_of(tmp_path)) == {0: [1, 2, 3, 4, 5], 1: [1, 2, 3, 4, 5]}


def test_gym_backend_records_the_video_after_the_last_update(tmp_path):
    pytest.importorskip("pygame")
    video = tmp_path / "episode.gif"
    part = run_gym(
        CONFIG,
        SEEDS,
        out_dir=tmp_path,
        video_path=video,
        options=RunOptions(chunk_updates=1, stop_after=2, progress=False),
    )
    assert not part.complete and not video.exists()
    backend = GymBackend(CONFIG, SEEDS, ids={"task": "swing"}, video_path=video)
    assert backend.ids == {"task": "swing"} and backend.seeds == SEEDS
    assert backend.guarded_metrics == ("policy_loss", "value_loss", "entropy", "approx_kl")
    result = run_loop(backend, out_dir=tmp_path / "other", options=OPTIONS)
    assert result.complete and video.stat().st_size > 0
    assert os.path.basename(result.checkpoint_dir) == "swing"
    assert backend.trainer.envs is None  # closed by the loop
