"""Env stepping in blocks: Brax's physics kept below the CPU batch-size cliff.

On a CPU, XLA's code for one vmapped Brax physics step slows down 3-5x per env once the
batch passes a size (about 1,024 rows for the pendulums here; docs/BENCHMARKS.md, "The
batch-size cliff"). Stepping the same batch as a ``lax.map`` over blocks of at most
``rows`` rows keeps every physics call below it and computes the same numbers: every env
is stepped by the same per-env function, only the batch it is vectorised in changes (so
results agree to float rounding, not bit for bit).

The rows of a block count everything that is vmapped together: when the trainer is itself
vmapped over seeds or grid points (the runner does this, and so does ``jax.vmap(train)``),
:func:`blocked_vmap` sees the outer axis through a custom batching rule and splits every
seed's envs so that ``seeds x envs per block <= rows``. Blocks are strided (block ``j``
holds envs ``j, j + nb, j + 2 nb, ...``), so when the env axis is split over devices each
device steps its own share of every block and no data moves between devices.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

#: Rows per physics call, by (platform, env, physics pipeline); 0 means unblocked: on CPU
#: the largest block before the cliff, as ``python -m experiments.bench --sections cliff``
#: measured it (docs/BENCHMARKS.md, "The batch-size cliff"). GPUs are not blocked.
ENV_BLOCKS: dict[tuple[str, str, str], int] = {
    ("cpu", "inverted_pendulum", "generalized"): 1024,
    ("cpu", "inverted_double_pendulum", "generalized"): 1024,
    ("cpu", "ant", "generalized"): 2048,
    ("cpu", "inverted_pendulum", "mjx"): 512,
    # MuJoCo Playground's DM Control tasks: no cliff up to Playground's published 2048 envs
    # (python -m experiments.bench --playground --sections cliff)
    ("cpu", "CartpoleSwingup", "mjx"): 0,
    ("cpu", "CheetahRun", "mjx"): 0,
}
#: The block of an env and pipeline the table does not list, per platform: on CPU the
#: smallest measured pick.
DEFAULT_BLOCKS: dict[str, int] = {"cpu": 512}


def default_env_block(env: str, backend: str, platform: str | None = None) -> int:
    """The measured block size for ``env`` on ``backend`` (:data:`ENV_BLOCKS`); 0: none.

    ``platform`` defaults to JAX's default backend (``"cpu"``, ``"gpu"``, ``"tpu"``).
    """
    platform = platform or jax.default_backend()
    return ENV_BLOCKS.get((platform, env, backend), DEFAULT_BLOCKS.get(platform, 0))


def block_shape(num_envs: int, rows: int, outer: int = 1) -> tuple[int, int]:
    """``(envs per block, blocks)`` for ``num_envs`` envs, ``outer`` vmapped copies of them.

    The block is the largest divisor of ``num_envs`` with ``outer x block <= rows`` (at
    least one env); ``rows == 0`` means one block. A batch that no divisor splits well
    (a prime ``num_envs``) is still split exactly, into more, smaller blocks.
    """
    if rows <= 0:
        return num_envs, 1
    target = max(1, rows // max(outer, 1))
    if num_envs <= target:
        return num_envs, 1
    block = max(d for d in range(1, target + 1) if num_envs % d == 0)
    return block, num_envs // block


def _stepped_in_blocks(fn, args, rows: int, outer: int):
    # ``args`` leaves are [outer, n, ...] when ``outer`` (an enclosing vmap), else [n, ...].
    lead = 1 if outer else 0
    n = jax.tree.leaves(args)[0].shape[lead]
    vfn = jax.vmap(fn)
    if outer:
        vfn = jax.vmap(vfn)
    block, num_blocks = block_shape(n, rows, outer or 1)
    if num_blocks == 1:
        return vfn(*args)

    def split(x):  # env e = i * num_blocks + j goes to block j, row i
        x = x.reshape(x.shape[:lead] + (block, num_blocks) + x.shape[lead + 1 :])
        return jnp.moveaxis(x, lead + 1, 0)

    def merge(x):
        x = jnp.moveaxis(x, 0, lead + 1)
        return x.reshape(x.shape[:lead] + (n,) + x.shape[lead + 2 :])

    out = jax.lax.map(lambda a: vfn(*a), jax.tree.map(split, args))
    return jax.tree.map(merge, out)


def blocked_vmap(fn, rows: int):
    """``jax.vmap(fn)`` over axis 0 of every argument, stepped in blocks of ``rows`` rows.

    Same results as ``jax.vmap(fn)`` (to float rounding). ``rows == 0`` is plain
    ``jax.vmap``. Under an enclosing ``jax.vmap`` (seeds, grid points), that axis counts
    toward the rows of a block; arguments it does not batch are broadcast.
    """
    if rows <= 0:
        return jax.vmap(fn)

    @custom_vmap
    def stepped(*args):
        return _stepped_in_blocks(fn, args, rows, 0)

    @stepped.def_vmap
    def _rule(axis_size, in_batched, *args):
        args = jax.tree.map(
            lambda x, batched: x if batched else jnp.broadcast_to(x, (axis_size, *x.shape)),
            args,
            tuple(in_batched),
        )
        out = _stepped_in_blocks(fn, args, rows, axis_size)
        return out, jax.tree.map(lambda _: True, out)

    return stepped
