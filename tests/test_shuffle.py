"""The update's shuffle is ``jax.random.permutation``'s permutation, element for element."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from cimppo_jax.ppo import shuffle


@pytest.mark.parametrize("n", [1, 2, 7, 64, 320, 8192, 10240])
def test_permutation_equals_jax(n):
    perm = jax.jit(shuffle.permutation, static_argnums=1)
    for seed in range(5):
        key = jax.random.PRNGKey(seed)
        np.testing.assert_array_equal(perm(key, n), jax.random.permutation(key, n))


def test_typed_keys_vmapped_and_rounds():
    keys = jax.random.split(jax.random.key(3), 4)
    got = jax.vmap(lambda k: shuffle.permutation(k, 9000))(keys)
    want = jax.vmap(lambda k: jax.random.permutation(k, 9000))(keys)
    np.testing.assert_array_equal(got, want)
    assert [shuffle.num_rounds(n) for n in (1, 64, 8192, 10**7)] == [0, 1, 2, 3]


def test_argsort_is_stable_on_ties():
    keys = jax.random.randint(jax.random.PRNGKey(0), (5000,), 0, 40).astype(jnp.uint32)
    want = lax.sort_key_val(keys, jnp.arange(5000, dtype=jnp.int32))[1]
    np.testing.assert_array_equal(jax.jit(shuffle.stable_argsort_u32)(keys), want)
    assert jax.jit(shuffle.stable_argsort_u32)(keys).dtype == jnp.int32
