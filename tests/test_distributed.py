"""A two-process ``jax.distributed`` run on localhost equals a one-process two-device run.

Two real processes (one CPU device each, gloo collectives) run ``run_brax`` on a tiny
config into one shared out dir; a third process runs the same config on two forced host
devices. All three start at once (tests/scripts/distributed.py).
"""

from __future__ import annotations

import csv
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "scripts", "distributed.py")
TIMEOUT_S = 300  # a stuck collective would otherwise hang the suite
NUM_UPDATES = 2  # the script's
TOL = 1e-5  # the same partition in both: only the collectives' summation order may differ


def _gloo_available() -> bool:
    # jax has no public query for its CPU collectives; this is what xla_bridge calls.
    try:
        from jax._src.lib import _jax
    except ImportError:
        return False
    return hasattr(_jax, "make_gloo_tcp_collectives")


pytestmark = [
    pytest.mark.slow,  # end to end (subprocesses, whole runs): CI runs them with -m slow
    pytest.mark.skipif(not _gloo_available(), reason="this jaxlib has no gloo CPU collectives"),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("distributed")
    dist, single = str(root / "dist"), str(root / "single")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    port = str(_free_port())
    procs = {
        f"process {i}": subprocess.Popen(
            [sys.executable, SCRIPT, port, str(i), dist],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for i in (0, 1)
    }
    procs["single"] = subprocess.Popen(
        [sys.executable, SCRIPT, "single", single],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(env, XLA_FLAGS="--xla_force_host_platform_device_count=2"),
    )
    outputs = {}
    try:
        for name, p in procs.items():
            outputs[name] = (*p.communicate(timeout=TIMEOUT_S), p.returncode)
    finally:
        for p in procs.values():  # one that failed leaves the other waiting on a collective
            if p.poll() is None:
                p.kill()
                p.communicate()
    return dist, single, outputs


def test_both_processes_and_the_single_run_finish(runs):
    _, _, outputs = runs
    for name, (_, stderr, rc) in outputs.items():
        assert rc == 0, f"{name} exited {rc}:\n{stderr[-3000:]}"
    assert "DONE 0" in outputs["process 0"][0]
    assert "DONE 1" in outputs["process 1"][0]


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_only_process_zero_logs_and_the_checkpoints_are_complete(runs):
    dist, single, _ = runs
    rows = _rows(os.path.join(dist, "metrics.csv"))  # one writer: one header, no doubled rows
    assert [(r["seed"], r["update"]) for r in rows] == [("0", "1"), ("0", "2")]
    for name in ("policy_loss", "value_loss", "approx_kl"):
        ref = [float(r[name]) for r in _rows(os.path.join(single, "metrics.csv"))]
        np.testing.assert_allclose([float(r[name]) for r in rows], ref, rtol=TOL, atol=1e-7)
    steps = os.listdir(os.path.join(dist, "checkpoints", "inverted_pendulum_kl_gaussian"))
    assert sorted(steps) == ["1", "2"]


def test_final_parameters_equal_a_one_process_two_device_run(runs):
    dist, single, _ = runs
    ref = np.load(os.path.join(single, "params-0.npz"))
    assert len(ref.files) > 0
    for process in (0, 1):
        got = np.load(os.path.join(dist, f"params-{process}.npz"))
        assert sorted(got.files) == sorted(ref.files)
        for name in ref.files:
            np.testing.assert_allclose(got[name], ref[name], rtol=TOL, atol=1e-7, err_msg=name)


def test_process_zero_writes_the_policy_the_single_run_writes(runs):
    # Only process 0 writes it; process 1 still joins the gather of the final parameters.
    from cimppo_jax.policy import load_policy

    dist, single, _ = runs
    got, ref = load_policy(dist, seed=0), load_policy(single, seed=0)
    assert got.info["update"] == ref.info["update"] == NUM_UPDATES
    obs = np.linspace(-1.0, 1.0, 5 * got.spec.obs_size, dtype=np.float32).reshape(5, -1)
    np.testing.assert_allclose(got.act_batch(obs), ref.act_batch(obs), rtol=TOL, atol=1e-6)
