"""MuJoCo Playground envs on the fused trainer: names, the missing extra, presets, a tiny
run with its exact resume, and (slow) a learning check with its replay.

Tests that need Playground skip without the extra (``pytest.importorskip``); the missing
extra's error is tested by hiding the module, so it runs either way.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from cimppo_jax import PenaltyConfig
from cimppo_jax.brax import playground
from cimppo_jax.brax.trainer import TrainConfig, is_playground_env
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig
from experiments import sweep

#: The cheapest task to compile here (one hinge, no constraints): the default group's.
FAST_TASK = "PendulumSwingup"


@pytest.fixture
def no_playground(monkeypatch):
    """Playground hidden, as where the extra is not installed (``import`` raises)."""
    playground._registry.cache_clear()
    monkeypatch.setitem(sys.modules, "mujoco_playground", None)
    yield
    playground._registry.cache_clear()


def test_without_the_extra_a_playground_env_is_one_line_with_the_install_command(
    no_playground, tmp_path, capsys
):
    with pytest.raises(ValueError, match="playground extra") as e:
        TrainConfig(env="CartpoleSwingup", backend="mjx")
    assert playground.INSTALL in str(e.value) and "\n" not in str(e.value)
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as e:
        sweep.main(["--env", "CartpoleSwingup", "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "\n".join(err) and playground.INSTALL in err[-1]
    assert not out.exists()


def test_brax_names_never_reach_playground(no_playground):
    assert not is_playground_env("inverted_pendulum")
    assert is_playground_env("playground:Anything") and is_playground_env("CheetahRun")
    with pytest.raises(ValueError, match="invalid env 'no_such_env'"):
        TrainConfig(env="no_such_env")


@pytest.fixture(scope="module")
def registry():
    pytest.importorskip("mujoco_playground")
    return playground.require()


def test_the_dm_control_tasks_are_playgrounds(registry):
    from mujoco_playground import dm_control_suite

    assert set(playground.DM_CONTROL_TASKS) == set(dm_control_suite.ALL_ENVS)
    assert set(playground.DM_CONTROL_TASKS) <= set(registry.ALL_ENVS)


def test_names_prefix_and_bad_input(registry, tmp_path, capsys):
    assert playground.check_name("playground:CartpoleSwingup") == "CartpoleSwingup"
    assert playground.canonical("playground:CartpoleSwingup") == "CartpoleSwingup"
    assert playground.canonical("playground:ant", ("ant",)) == "playground:ant"
    with pytest.raises(ValueError, match=r"unknown Playground env 'Nope'; valid choices"):
        TrainConfig(env="playground:Nope", backend="mjx")
    with pytest.raises(ValueError, match="backend 'mjx'.*not 'generalized'"):
        TrainConfig(env="CartpoleSwingup", backend="generalized")
    with pytest.raises(SystemExit):
        sweep.main(["--env", "playground:Nope", "--out", str(tmp_path / "run")])
    assert "unknown Playground env 'Nope'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_the_preset_is_playgrounds_published_ppo_with_the_cpu_env_count(registry):
    from cimppo_jax.brax.presets import PLAYGROUND_CPU, brax_config

    rl = playground.ppo_settings("CartpoleSwingup")
    config = brax_config("CartpoleSwingup", PenaltyConfig(penalty="cim"))
    hp = config.hparams
    assert (config.backend, config.num_envs) == ("mjx", PLAYGROUND_CPU["num_envs"])
    assert config.max_episode_steps == registry.get_default_config("CartpoleSwingup").episode_length
    assert config.action_repeat == rl.action_repeat
    assert (config.unroll_length, config.total_steps) == (rl.unroll_length, rl.num_timesteps)
    assert config.ppo.num_minibatches == rl.num_minibatches
    assert config.ppo.num_epochs == PLAYGROUND_CPU["num_epochs"] < rl.num_updates_per_batch
    assert config.ppo.normalize_obs and config.ppo.max_grad_norm is None
    assert config.ppo.network.actor_widths == (32,) * 4
    assert config.ppo.network.critic_widths == (256,) * 5
    for got, want in (
        (hp.gamma, rl.discounting),
        (hp.actor_lr, rl.learning_rate),
        (hp.critic_lr, rl.learning_rate),
        (hp.ent_coef, rl.entropy_cost),
        (hp.reward_scale, rl.reward_scaling),
    ):
        assert math.isclose(float(got), float(want)), (got, want)
    assert playground.env_settings("BallInCup")["episode_length"] == 1000
    assert math.isclose(float(brax_config("BallInCup", PenaltyConfig()).hparams.gamma), 0.95)


def tiny_config(**kw):
    """4 envs x 8 steps of PendulumSwingup per update, episodes of 8 steps, stepped in
    blocks of 4 rows (2 seeds: 2 envs of each per physics call)."""
    base = dict(
        env=FAST_TASK,
        backend="mjx",
        env_block=4,
        num_envs=4,
        unroll_length=8,
        total_steps=4 * 8 * 2,
        max_episode_steps=8,
        num_eval_episodes=2,
        ppo=PPOConfig(
            num_minibatches=2,
            num_epochs=1,
            network=NetworkConfig(actor_widths=(8,), critic_widths=(8,)),
        ),
        hparams=Hyperparams(actor_lr=1e-2, critic_lr=1e-2, penalty=PenaltyConfig(penalty="cim")),
    )
    base.update(kw)
    return TrainConfig(**base)


def _rows(path):
    from cimppo_jax.runs import read_rows

    return [{k: v for k, v in r.items() if k not in ("sps", "wall_time")} for r in read_rows(path)]


@pytest.fixture(scope="module")
def tiny_runs(registry, tmp_path_factory):
    """Two updates of two seeds whole, and stopped after one and resumed (one compile)."""
    from cimppo_jax.brax.runner import run_brax
    from cimppo_jax.runs import RunOptions

    config = tiny_config()
    root = tmp_path_factory.mktemp("playground")
    opts = dict(chunk_updates=1, eval_every=2, progress=False)
    whole = run_brax(config, [0, 1], out_dir=root / "whole", options=RunOptions(**opts))
    part = run_brax(
        config, [0, 1], out_dir=root / "split", options=RunOptions(stop_after=1, **opts)
    )
    rest = run_brax(config, [0, 1], out_dir=root / "split", resume=True, options=RunOptions(**opts))
    return config, whole, part, rest, _rows(root / "whole" / "metrics.csv"), root


def test_a_tiny_playground_run_trains(tiny_runs):
    config, whole, _, _, rows, _ = tiny_runs
    assert whole.complete and len(rows) == 2 * 2
    assert [int(r["step"]) for r in rows] == [32, 32, 64, 64]  # update-major
    for r in rows:
        assert float(r["approx_kl"]) > 0 and np.isfinite(float(r["value_loss"]))
        # each env ends an episode at the 8-step time limit, every update
        assert float(r["episode_length"]) == config.max_episode_steps
    assert [r["eval_return"] != "" for r in rows] == [False, False, True, True]
    assert {r["env"] for r in rows} == {FAST_TASK}


def test_a_stopped_playground_run_resumes_exactly(tiny_runs):
    _, _, part, rest, rows, root = tiny_runs
    assert not part.complete and part.updates_done == 1
    assert rest.complete and rest.updates_done == 2
    assert _rows(root / "split" / "metrics.csv") == rows


#: Eval returns of CartpoleSwingup's deterministic policy after 1 and 2 updates of the preset
#: were 76 and 68 (the pole hangs; a swing-up by chance scores little): 150 is out of reach.
UNTRAINED_REACH = 150


@pytest.mark.slow
def test_cartpole_swingup_learns_and_replays(registry, tmp_path):
    """The sweep's preset run, 40 updates (307k env steps), with its replay: the same run
    reached an eval return of 342 here (docs/USAGE.md, "MuJoCo Playground envs")."""
    from cimppo_jax.runs import read_rows

    out = tmp_path / "run"
    argv = ["--env", "CartpoleSwingup", "--penalty", "cim", "--seeds", "1", "--out", str(out)]
    argv += ["--total-steps", "307200", "--eval-every", "20", "--chunk-updates", "10"]
    sweep.main([*argv, "--num-eval-envs", "16", "--video", "--no-progress"])
    evals = [float(r["eval_return"]) for r in read_rows(out / "metrics.csv") if r["eval_return"]]
    assert len(evals) == 2 and evals[-1] > UNTRAINED_REACH, evals
    (video,) = (out / "videos").glob("CartpoleSwingup_*.html")
    with open(video) as f:
        assert "<html" in f.read(500).lower()
