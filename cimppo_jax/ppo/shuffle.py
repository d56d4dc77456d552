"""``jax.random.permutation(key, n)``, the same permutation, from cheaper sorts.

jax shuffles ``arange(n)`` by sorting it along fresh random 32-bit keys, a few rounds
(``ceil(3 ln n / ln(2^32 - 1))``; two for the update's batches of 8k to 10k). Each round
is a stable sort of (key, value) pairs, which XLA's CPU runtime runs through its generic
multi-operand comparator, several times slower than a sort of one array of integers.

Here each round sorts one array instead: the 32-bit key in the high half of a 64-bit word
and the element's position in the low half. The words are distinct, so their ascending
order is the stable order of the keys (equal keys stay in position order), and the low
halves read off the sorted words are the stable argsort; the round's output is the
previous round's values gathered by it, exactly what ``lax.sort_key_val`` returns. Only
the packing and the sort use 64-bit integers (``jax.enable_x64`` around them, whatever
the caller's setting); the random bits are jax's own.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax


def num_rounds(n: int) -> int:
    """The number of sorting rounds ``jax.random.permutation`` makes for ``n`` elements."""
    return int(np.ceil(3 * np.log(max(1, n)) / np.log(np.iinfo(np.uint32).max)))


def stable_argsort_u32(keys: jax.Array) -> jax.Array:
    """The stable ascending argsort (``int32``) of a vector of ``uint32`` keys."""
    n = keys.shape[0]
    if n > 2**32:
        raise ValueError(f"positions of {n} elements do not fit in 32 bits")
    with jax.enable_x64(True):
        words = (keys.astype(jnp.uint64) << 32) | jnp.arange(n, dtype=jnp.uint64)
        words = lax.sort(words, is_stable=False)  # distinct words: any sort is stable
        return (words & jnp.uint64(0xFFFFFFFF)).astype(jnp.int32)


def permutation(key: jax.Array, n: int) -> jax.Array:
    """``jax.random.permutation(key, n)`` for a raw ``uint32[2]`` or typed PRNG key."""
    x = jnp.arange(n)
    for _ in range(num_rounds(n)):
        key, subkey = jax.random.split(key)
        x = x[stable_argsort_u32(jax.random.bits(subkey, (n,), jnp.uint32))]
    return x
