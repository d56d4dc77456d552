"""Policies as artefacts: every run writes them; load_policy and the exported program act as
the trainer's deterministic evaluation, without the trainer."""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import numpy as np
import pytest
from test_brax_runner import tiny_config
from test_gym_runner import CONFIG, OPTIONS

from cimppo_jax import load_policy
from cimppo_jax.gym.runner import GymBackend
from cimppo_jax.policy import policy_paths
from cimppo_jax.ppo.agent import act
from cimppo_jax.runs.loop import RunOptions, run_loop

GRID = {"alpha": [0.5, 2.0]}


@pytest.fixture(scope="module")
def gym_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("gym-policy")
    config = CONFIG.replace(total_steps=2 * 64)
    backend = GymBackend(config, [0, 1], grid=GRID)
    result = run_loop(backend, out_dir=out, options=OPTIONS)
    return out, backend, result


def _row(params, i):
    return jax.tree.map(lambda x: np.asarray(x)[i], params)


def test_a_run_writes_one_policy_per_grid_point_and_seed(gym_run):
    out, backend, result = gym_run
    paths = policy_paths(out)
    assert len(paths) == 4
    info = json.loads(open(f"{paths[0]}/policy.json").read())
    assert info["format"] == "cimppo-policy/1" and info["update"] == result.updates_done == 2
    assert {(i["seed"], i["grid_point"]["alpha"]) for i in map(_info, paths)} == {
        (0, 0.5), (1, 0.5), (0, 2.0), (1, 2.0)
    }  # fmt: skip


def _info(path):
    with open(f"{path}/policy.json") as f:
        return json.load(f)


def test_loaded_policy_acts_as_the_trainers_deterministic_evaluation(gym_run):
    out, backend, result = gym_run
    params = backend.params_of(result.state)
    obs = np.random.default_rng(0).normal(size=(4 * 3, 3)).astype(np.float32) * 2
    trainer = np.asarray(backend.trainer._mean_policy(params, obs)).reshape(4, 3, -1)
    for i, (seed, alpha) in enumerate([(0, 0.5), (1, 0.5), (0, 2.0), (1, 2.0)]):
        policy = load_policy(out, seed=seed, alpha=alpha)
        rows = obs.reshape(4, 3, -1)[i]
        np.testing.assert_allclose(np.asarray(policy.act_batch(rows)), trainer[i], atol=1e-6)
        np.testing.assert_allclose(np.asarray(policy.act(rows[0])), trainer[i, 0], atol=1e-6)
    low, high = policy.spec.action_low, policy.spec.action_high
    assert (low, high) == ((-2.0,), (2.0,))  # Pendulum's torque bounds
    with pytest.raises(ValueError, match=r"no policy for seed=7"):
        load_policy(out, seed=7)
    with pytest.raises(ValueError, match=r"several policies \(name the grid point\)"):
        load_policy(out, seed=0)


def test_the_exported_program_runs_without_the_project(gym_run):
    out, _, _ = gym_run
    policy = load_policy(out, seed=1, alpha=2.0)
    obs = np.random.default_rng(1).normal(size=(5, 3)).astype(np.float32)
    code = (
        "import json, sys, numpy as np; from jax import export; "
        f"e = export.deserialize(bytearray(open({policy.path + '/policy.jax_export'!r}, 'rb')"
        f".read())); a = e.call(np.asarray({obs.tolist()}, np.float32)); "
        "print(json.dumps([np.asarray(a).tolist(), sorted(m for m in sys.modules "
        "if m.split('.')[0] in ('cimppo_jax', 'brax', 'gymnasium', 'flax'))]))"
    )
    run = subprocess.run(
        [sys.executable, "-I", "-c", code], capture_output=True, text=True, timeout=300, cwd="/"
    )
    assert run.returncode == 0, run.stderr[-2000:]
    actions, loaded = json.loads(run.stdout.strip().splitlines()[-1])
    assert loaded == []
    np.testing.assert_allclose(actions, np.asarray(policy.act_batch(obs)), atol=1e-6)


def test_loading_a_policy_imports_no_env_library(gym_run):
    out, _, _ = gym_run
    code = (
        "import sys; from cimppo_jax import load_policy; "
        f"p = load_policy({str(out)!r}, seed=0, alpha=0.5); p.act([0.1, 0.2, 0.3]); "
        "print([m for m in ('brax', 'gymnasium', 'envpool', 'mujoco') if m in sys.modules])"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.slow  # compiles a Brax program of its own
def test_a_brax_run_writes_policies_that_act_as_its_evaluation(tmp_path):
    from cimppo_jax.brax.runner import BraxBackend

    config = tiny_config(num_updates=2)
    backend = BraxBackend(config, [0, 1])
    result = run_loop(
        backend, out_dir=tmp_path, options=RunOptions(chunk_updates=2, progress=False)
    )
    params = backend.params_of(result.state)
    network = config.ppo.network.make(1)
    obs = np.random.default_rng(2).normal(size=(6, 4)).astype(np.float32)
    for i, seed in enumerate([0, 1]):
        mean, _ = act(network, _row(params, i), obs, None, config.ppo.normalize_obs, True)
        policy = load_policy(tmp_path, seed=seed)
        assert policy.spec.obs_size == 4 and policy.spec.action_low == (-1.0,)
        np.testing.assert_allclose(
            np.asarray(policy.act_batch(obs)), np.clip(np.asarray(mean), -1, 1), atol=1e-6
        )


def test_evaluating_from_policy_files_matches_the_trainers_evaluation(gym_run):
    from experiments import evaluate

    out, backend, result = gym_run
    policies = evaluate.row_policies(out, "Pendulum-v1_cim_triangular", [0, 1], GRID)
    assert [(p.info["seed"], p.info["grid_point"]["alpha"]) for p in policies] == [
        (0, 0.5), (1, 0.5), (0, 2.0), (1, 2.0)
    ]  # fmt: skip
    returns, lengths = evaluate.evaluate_gym(backend.config, policies, 2)
    want, want_lengths = backend.trainer.evaluate(
        backend.params_of(result.state), 2, round_=evaluate.EVAL_ROUND
    )
    np.testing.assert_allclose(returns, want, rtol=1e-5)
    np.testing.assert_array_equal(lengths, want_lengths)
