"""A jax-only program that hangs XLA's CPU runtime (jax 0.10.2): vmapped orthogonal inits.

    XLA_FLAGS=--xla_cpu_enable_concurrency_optimized_scheduler=false \\
        python experiments/repro/xla_cpu_hang.py --seeds 5 --calls 20

Needs only jax. One jitted program draws the six weight matrices of a small actor-critic
(24 -> 64 -> 64 -> 4 and 24 -> 64 -> 64 -> 1) with ``jax.nn.initializers.orthogonal``,
``jax.vmap``-ed over ``--seeds`` PRNG keys, so that it holds six independent batched QR
factorisations (LAPACK ``geqrf`` custom calls). The program is run ``--calls`` times with
fresh keys; each call prints ``call <i>``, and ``done <calls> <seconds>`` ends a run that
did not hang. A hung run stops printing with every thread idle. ``--lax-map`` computes
the seeds one after another (``jax.lax.map``) instead: every QR then has a batch of one.
"""

from __future__ import annotations

import argparse
import sys
import time

import jax

SHAPES = ((24, 64), (64, 64), (64, 4), (24, 64), (64, 64), (64, 1))


def init(key):
    """The six orthogonal weight matrices of one seed."""
    keys = jax.random.split(key, len(SHAPES))
    ortho = jax.nn.initializers.orthogonal()
    return [ortho(k, shape) for k, shape in zip(keys, SHAPES, strict=True)]


def main(
    seeds: int = 5, calls: int = 20, compiler_options: dict | None = None, lax_map: bool = False
) -> float:
    batched = (lambda keys: jax.lax.map(init, keys)) if lax_map else jax.vmap(init)
    program = jax.jit(batched, compiler_options=compiler_options)
    start = time.perf_counter()
    for i in range(calls):
        keys = jax.random.split(jax.random.PRNGKey(i), seeds)
        jax.block_until_ready(program(keys))
        print(f"call {i}", flush=True)
    seconds = time.perf_counter() - start
    print(f"done {calls} {seconds:.2f}", flush=True)
    return seconds


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0], allow_abbrev=False)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--calls", type=int, default=20)
    p.add_argument("--lax-map", action="store_true", help="one seed after another")
    args = p.parse_args()
    main(args.seeds, args.calls, lax_map=args.lax_map)
    sys.exit(0)
