"""Shared test set-up: one persistent XLA compilation cache for the whole session.

Many tests build the same small programs (the runner rebuilds its jitted chunk for every
run); the cache turns the second compilation of an identical program into a disk read.
"""

import os
import tempfile

import jax
import pytest

_CACHE = os.environ.get("CIMPPO_TEST_JAX_CACHE") or os.path.join(
    tempfile.gettempdir(), "cimppo-jax-test-cache"
)
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@pytest.fixture
def rng():
    return jax.random.PRNGKey(0)
