"""The public API: every name importable from ``cimppo_jax``, and a loss costs only jax."""

import importlib
import subprocess
import sys

import pytest

import cimppo_jax

HEAVY = ("flax", "distrax", "scipy", "brax", "gymnasium", "optax")


def test_importing_the_losses_loads_jax_and_chex_only():
    code = (
        "import sys; from cimppo_jax import policy_cim, cim_objective, clip_objective, "
        f"gaussian_kl; print([m for m in {HEAVY!r} if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_every_public_name_is_its_modules_object():
    assert len(cimppo_jax.__all__) == len(set(cimppo_jax.__all__)) > 30
    for name in cimppo_jax.__all__:
        module = importlib.import_module(cimppo_jax._EXPORTS[name])
        assert getattr(cimppo_jax, name) is getattr(module, name), name
    assert set(cimppo_jax.__all__) <= set(dir(cimppo_jax))
    namespace = {}
    exec("from cimppo_jax import *", namespace)
    assert set(cimppo_jax.__all__) <= set(namespace)


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'polcy_cim'"):
        cimppo_jax.polcy_cim  # noqa: B018
    with pytest.raises(ImportError):
        exec("from cimppo_jax import polcy_cim", {})


def test_checking_a_network_or_gym_string_loads_no_penalty_table():
    code = (
        "import sys; import cimppo_jax.ppo.networks, cimppo_jax.validation; "
        "print('cimppo_jax.penalties' in sys.modules, 'cimppo_jax.penalties.config' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[-2:] == ["False", "False"]
