"""Shared test set-up: one persistent XLA compilation cache, and the order of the files.

Many tests build the same small programs (the runner rebuilds its jitted chunk for every
run); the cache turns the second compilation of an identical program into a disk read.
The workers of pytest-xdist share it.

The suite runs on ``-n auto --dist loadfile`` (pyproject's addopts): each test file goes
whole to one worker, so its module-scoped compiled fixtures are built once. Files are
handed out in collection order, so the slowest (measured with ``--durations``) come first:
the last file a worker takes is then a short one and the workers finish together.
"""

import os

import jax
import pytest

from cimppo_jax.compat import avoid_cpu_scheduler_stall

# The suite is an entry point that trains (and its subprocesses inherit the variable).
avoid_cpu_scheduler_stall()
# In the checkout, not the system's temp folder: a fresh clone starts cold, as CI does.
_CACHE = os.environ.get("CIMPPO_TEST_JAX_CACHE") or os.path.join(
    os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".jax-test-cache"
)
jax.config.update("jax_compilation_cache_dir", _CACHE)
# The scripts the tests start share it too (experiments.xla_cache), never the user's.
os.environ["CIMPPO_XLA_CACHE"] = _CACHE
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


#: The slowest files, slowest first (compile-bound: subprocesses, notebooks, training).
SLOW_FILES = (
    # the end-to-end group (-m slow) first: it runs on its own
    "test_notebooks.py",
    "test_parallel.py",
    "test_distributed.py",
    "test_faults.py",
    "test_stall_sweep.py",
    "test_fair_comparison.py",
    "test_bench.py",
    "test_grid.py",
    "test_sweep_brax.py",
    "test_brax_peer.py",
    # the default run, slowest first
    "test_brax_runner.py",
    "test_envpool.py",
    "test_playground.py",
    "test_policy.py",
    "test_brax_trainer.py",
    "test_checkpoint.py",
    "test_gym_sweep.py",
    "test_watchdog.py",
    "test_gym_learning.py",
    "test_numpy_policy.py",
    "test_sweep_grid.py",
    "test_gym_trainer.py",
    "test_update.py",
    "test_gym_grid.py",
    "test_compat.py",
    "test_gym_runner.py",
    "test_gym_envs.py",
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(SLOW_FILES)}
    # sort is stable: the tests of a file keep their order
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture
def rng():
    return jax.random.PRNGKey(0)
