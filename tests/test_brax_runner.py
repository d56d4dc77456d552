"""The Brax runner: exact resume, the backend's ids, and a real process stopped by a signal."""

from __future__ import annotations

import glob
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cimppo_jax import PenaltyConfig
from cimppo_jax.brax.runner import BraxBackend, run_brax
from cimppo_jax.brax.trainer import TrainConfig
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.runs import Checkpointer, RunOptions, read_rows
from cimppo_jax.runs.configio import config_from_dict

TINY_PPO = PPOConfig(
    num_minibatches=2,
    num_epochs=1,
    network=NetworkConfig(actor_widths=(32, 32), critic_widths=(32, 32)),
)
TESTS = os.path.dirname(os.path.abspath(__file__))


def tiny_config(num_updates=6, penalty="cim"):
    """16 envs x 8 steps per update on inverted_pendulum: compiles and runs in seconds.

    Stepped in blocks of 8 rows (2 seeds: 4 envs of each per physics call), so the exact
    resume below holds for the blocked program.
    """
    return TrainConfig(
        env="inverted_pendulum",
        env_block=8,
        num_envs=16,
        unroll_length=8,
        total_steps=16 * 8 * num_updates,
        max_episode_steps=50,
        num_eval_episodes=4,
        ppo=TINY_PPO,
        hparams=Hyperparams(
            gamma=0.97, actor_lr=1e-3, critic_lr=1e-3, penalty=PenaltyConfig(penalty=penalty)
        ),
    )


def _rows(path):
    return [{k: v for k, v in r.items() if k not in ("sps", "wall_time")} for r in read_rows(path)]


def test_resume_is_exact(tmp_path):
    config = tiny_config()
    opts = dict(chunk_updates=2, eval_every=4, progress=False)
    run_brax(config, [0, 1], out_dir=tmp_path / "a", options=RunOptions(**opts))
    part = run_brax(
        config, [0, 1], out_dir=tmp_path / "b", options=RunOptions(stop_after=2, **opts)
    )
    assert not part.complete and part.updates_done == 2
    with pytest.raises(FileExistsError, match="resume"):
        run_brax(config, [0, 1], out_dir=tmp_path / "b", options=RunOptions(**opts))
    rest = run_brax(config, [0, 1], out_dir=tmp_path / "b", resume=True, options=RunOptions(**opts))
    assert rest.complete
    a, b = _rows(tmp_path / "a" / "metrics.csv"), _rows(tmp_path / "b" / "metrics.csv")
    assert len(a) == len(b) == 2 * 6
    assert a == b
    assert [r["eval_return"] != "" for r in a] == [int(r["update"]) in (4, 6) for r in a]
    assert os.path.basename(rest.checkpoint_dir) == "inverted_pendulum_cim_gaussian"
    assert list(a[0])[:4] == ["env", "penalty", "kernel", "seed"]


def test_a_chunk_compiles_once_however_often_it_runs():
    # Brax's step returns weakly typed done/info leaves; unless the chunk's output state has
    # the types of its input, the second call compiles the whole program again.
    backend = BraxBackend(tiny_config(), [0, 1])  # the programs of test_resume_is_exact
    state = backend.init_state()
    for _ in range(3):
        state, _ = backend.advance(state, 2)
    assert backend._chunk_of(2)._cache_size() == 1


def test_a_run_after_precompile_in_another_thread_compiles_nothing(tmp_path, monkeypatch, caplog):
    # The sweep compiles its next run in a background thread while the current one
    # trains; the run must then find its programs ready, not compile them again.
    import logging
    import re
    import threading

    import jax

    from cimppo_jax.brax import runner

    monkeypatch.setattr(runner, "_PROGRAMS", {})  # this test's own jitted programs
    monkeypatch.setattr(runner, "_EVALUATIONS", {})
    # test_resume_is_exact's programs: from the persistent compilation cache, when it ran first
    config = tiny_config()

    def compiled():  # the programs jax logged as compiled since the last call
        names = re.findall(r"Compiling (\S+)", caplog.text)
        caplog.clear()
        return names

    programs = {"jit(init)", "jit(chunk)", "jit(evaluate)"}
    jax.config.update("jax_log_compiles", True)
    try:
        with caplog.at_level(logging.WARNING):
            ahead = BraxBackend(config, [0, 1])
            thread = threading.Thread(target=ahead.precompile, args=([2],))
            thread.start()
            thread.join()
            before = compiled()
            result = run_brax(
                config,
                [0, 1],
                out_dir=tmp_path,
                options=RunOptions(chunk_updates=2, eval_every=4, progress=False),
            )
            during = compiled()
    finally:
        jax.config.update("jax_log_compiles", False)
    assert programs <= set(before)
    assert result.complete and result.final_eval is not None
    assert programs.isdisjoint(during), during


def test_every_penalty_shares_one_compiled_evaluation():
    # The evaluation reads no penalty: a sweep over penalties compiles it once.
    backends = [BraxBackend(tiny_config(penalty=p), [0, 1]) for p in ("cim", "clip", "kl")]
    assert len({id(b._evaluate) for b in backends}) == 1
    assert len({id(b._chunk_of) for b in backends}) == 3
    state = backends[0].init_state()  # the same network and params for every penalty
    for b in backends:
        b.evaluate(state, 0)
    assert backends[0]._evaluate._cache_size() == 1


def test_brax_backend_settings():
    config = tiny_config()
    backend = BraxBackend(config, [3, 4], ids={"run": "x"})
    assert backend.ids == {"run": "x"} and backend.seeds == [3, 4]
    assert backend.num_updates == 6 and backend.steps_per_update == 128
    assert backend.guarded_metrics == ("policy_loss", "value_loss", "entropy", "approx_kl")
    assert backend.progress_metric == "episode_return"
    assert backend.meta["backend"] == "brax"
    assert config_from_dict(TrainConfig, backend.meta["config"]) == config  # every setting
    assert BraxBackend(config).ids == {
        "env": "inverted_pendulum",
        "penalty": "cim",
        "kernel": "gaussian",
    }
    with pytest.raises(ValueError, match="config must be a TrainConfig, got dict"):
        BraxBackend({}, [0])


# A run of 400 updates, one per chunk, each checkpointed: it is still running when the
# signal comes. conftest sets the tests' compilation cache.
CHILD = """
import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # a terminal's, whoever started us
sys.path.insert(0, sys.argv[2])
import conftest
from test_brax_runner import tiny_config
from cimppo_jax.brax.runner import run_brax
from cimppo_jax.runs import RunOptions
run_brax(tiny_config(400), [0, 1], out_dir=sys.argv[1],
         options=RunOptions(chunk_updates=2, progress=False))
"""
# Seeds and chunk as in test_resume_is_exact: the child's program is that test's, so it
# comes from the compilation cache instead of compiling again.


@pytest.mark.slow  # a real process and real signals: the fault suite's family
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_a_real_run_with_one_checkpoint_and_one_hint(tmp_path, signum):
    out = tmp_path / "run"
    ckpt_dir = out / "checkpoints" / "inverted_pendulum_cim_gaussian"
    env = dict(os.environ, PYTHONPATH=os.path.dirname(TESTS))
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(out), TESTS],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 300  # imports and compilation on a busy machine
        while not (ckpt_dir.is_dir() and any(p.isdigit() for p in os.listdir(ckpt_dir))):
            assert child.poll() is None, child.communicate()
            assert time.monotonic() < deadline, "no checkpoint after 300 s"
            time.sleep(0.02)
        child.send_signal(signum)
        stdout, stderr = child.communicate(timeout=120)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode != 0 and "KeyboardInterrupt" in stderr, stderr[-2000:]
    assert stdout.count("rerun with --resume") == 1, stdout
    assert not glob.glob(str(ckpt_dir / "*orbax-checkpoint-tmp*"))
    step = Checkpointer(ckpt_dir).latest_step()
    assert 2 <= step < 400
    # it resumes where it stopped: two more updates, no row missing or twice
    opts = RunOptions(chunk_updates=2, stop_after=step + 2, progress=False)
    result = run_brax(tiny_config(400), [0, 1], out_dir=out, resume=True, options=opts)
    assert result.updates_done == step + 2
    rows = read_rows(out / "metrics.csv")
    for seed in ("0", "1"):
        assert [int(r["update"]) for r in rows if r["seed"] == seed] == list(range(1, step + 3))
    assert np.all(np.isfinite([float(r["policy_loss"]) for r in rows]))


def test_resume_with_other_settings_is_refused_even_without_config_json(tmp_path):
    """The checkpoint carries the resolved config: alpha 1 cannot be resumed as alpha 5."""
    config = tiny_config(num_updates=4)
    # seeds and chunk of test_resume_is_exact: its compiled program, from the cache
    opts = RunOptions(chunk_updates=2, progress=False, stop_after=2)
    run_brax(config, [0, 1], out_dir=tmp_path, options=opts)
    other = config.replace(hparams=config.hparams.replace(penalty=PenaltyConfig(alpha=5.0)))
    with pytest.raises(ValueError, match=r"config\.hparams\.penalty\.alpha was 1\.0, now 5\.0"):
        run_brax(other, [0, 1], out_dir=tmp_path, resume=True, options=opts)
