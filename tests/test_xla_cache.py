"""The scripts' persistent compilation cache: on by default in its own directory, moved or
turned off by ``CIMPPO_XLA_CACHE``, and a cache the user set up is left alone. Each case
runs in a fresh process (jax's config is process-wide)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CODE = (
    "import jax; from experiments.xla_cache import enable_compilation_cache as e; "
    "print(e(), jax.config.jax_compilation_cache_dir)"
)


def _run(tmp_path, **env):
    base = {k: v for k, v in os.environ.items() if not k.startswith(("CIMPPO_", "JAX_"))}
    base["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    out = subprocess.run(
        [sys.executable, "-c", CODE],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env={**base, **env},
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.split()


@pytest.mark.parametrize(
    "env, expected",
    [
        ({}, "xdg/cimppo-jax/xla"),
        ({"CIMPPO_XLA_CACHE": "{tmp}/mine"}, "mine"),
        ({"JAX_COMPILATION_CACHE_DIR": "{tmp}/users"}, "users"),
    ],
)
def test_the_cache_directory(tmp_path, env, expected):
    env = {k: v.format(tmp=tmp_path) for k, v in env.items()}
    returned, configured = _run(tmp_path, **env)
    assert returned == configured == str(tmp_path / expected)


def test_off_turns_it_off(tmp_path):
    assert _run(tmp_path, CIMPPO_XLA_CACHE="off") == ["None", "None"]
