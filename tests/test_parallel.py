"""Data-parallel training over forced CPU devices (a subprocess: XLA_FLAGS precede jax)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

# End to end (subprocesses, whole runs): CI runs them with `pytest -m slow`.
pytestmark = pytest.mark.slow

SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "scripts", "multi_device.py")
TOL = 2e-4  # float summation order differs between partitions; nothing else may


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    out = subprocess.run(
        [sys.executable, SCRIPT, str(tmp_path_factory.mktemp("multi"))],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert out.returncode == 0, out.stderr[-4000:]
    line = next(x for x in out.stdout.splitlines() if x.startswith("REPORT "))
    return json.loads(line[len("REPORT ") :])


def test_four_forced_devices(report):
    assert report["num_devices"] == 4


@pytest.mark.parametrize("run", ["4-envs", "2-seeds"])
def test_a_run_on_several_devices_equals_one_device(report, run):
    r = report[run]
    assert r["params_max_rel"] < TOL and r["metrics_max_rel"] < TOL
    devices = int(run[0])
    assert r["env_state_devices"] == devices
    if run.endswith("envs"):
        assert r["params_identical_on_every_device"] is True
        assert r["env_state_shard_shape"][1] == 16 // devices  # [seeds, envs / D, ...]
    else:
        assert r["env_state_shard_shape"][0] == 2 // devices  # whole seeds per device


def test_bad_device_counts_are_one_line_errors(report):
    e = report["errors"]
    assert e["3-envs"] == (
        "num_envs=16 does not divide over 3 devices; choose a multiple of 3 or another device count"
    )
    assert e["5-envs"].startswith("invalid devices 5; valid choices are 1 to 4")
    assert e["4-seeds"].startswith("seeds=2 does not divide over 4 devices")


def test_a_checkpoint_written_on_four_devices_resumes_on_one(report):
    r = report["resume_4_to_1"]
    assert r["rows"] == [8, 8] and r["same_keys"]
    assert r["max_rel"] < TOL
