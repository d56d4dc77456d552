"""Matmul FLOP counts of a jaxpr, and this machine's measured ``jnp.dot`` rate."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import jax
import jax.extend.core as jax_core
import jax.numpy as jnp

from experiments.bench.stats import median
from experiments.bench.timing import Program, compile_ahead, timed


def sub_jaxprs(value):
    """The jaxprs inside an equation parameter (a jaxpr, a closed jaxpr, or a tuple of them)."""
    if isinstance(value, jax_core.ClosedJaxpr):
        return [value.jaxpr]
    if isinstance(value, jax_core.Jaxpr):
        return [value]
    if isinstance(value, (tuple, list)):
        return [j for v in value for j in sub_jaxprs(v)]
    return []


def _dot_flops(eqn) -> int:
    lhs, rhs = (v.aval.shape for v in eqn.invars[:2])
    (_, rhs_contract), (_, rhs_batch) = eqn.params["dimension_numbers"]
    rhs_free = [d for i, d in enumerate(rhs) if i not in set(rhs_contract) | set(rhs_batch)]
    # every output element is a length-K dot product: 2 K flops; prod(lhs) = batch * K * free
    return 2 * math.prod(lhs) * math.prod(rhs_free)


def jaxpr_matmul_flops(jaxpr) -> tuple[int, int]:
    """``(flops, while_loops)``: matmul FLOPs of a jaxpr, loops multiplied out.

    Counts ``dot_general`` (every dense layer, forward and backward) at ``2 x`` multiply-adds;
    a ``scan`` body counts ``length`` times, a ``cond`` its most expensive branch. A
    ``while`` loop's trip count is unknown here: its body counts once, and the number of
    such loops is returned so the caller can tell whether the count is exact.
    """
    flops, whiles = 0, 0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "dot_general":
            flops += _dot_flops(eqn)
            continue
        subs = [(k, j) for k, v in eqn.params.items() for j in sub_jaxprs(v)]
        if not subs:
            continue
        counts = [(k, *jaxpr_matmul_flops(j)) for k, j in subs]
        if name == "cond":
            flops += max(f for _, f, _ in counts)
            whiles += max(w for _, _, w in counts)
        else:
            mult = int(eqn.params["length"]) if name == "scan" else 1
            flops += mult * sum(f for _, f, _ in counts)
            whiles += sum(w for _, _, w in counts) + (name == "while")
    return flops, whiles


def matmul_flops(fn: Callable, *args) -> tuple[int, int]:
    """:func:`jaxpr_matmul_flops` of ``fn(*args)`` (traced, not run)."""
    return jaxpr_matmul_flops(jax.make_jaxpr(fn)(*args).jaxpr)


def _square(n: int):
    key_a, key_b = jax.random.split(jax.random.PRNGKey(n))
    return (jax.random.normal(k, (n, n), jnp.float32) for k in (key_a, key_b))


def measure_matmul_peak(sizes: Sequence[int] = (1024, 2048), repeats: int = 5) -> dict:
    """This machine's float32 matmul rate: the best median over square ``jnp.dot`` sizes."""
    per_size = {}
    for n in sizes:
        a, b = _square(n)
        dot = jax.jit(jnp.dot).lower(a, b).compile()
        jax.block_until_ready(dot(a, b))
        times = [timed(dot, a, b)[1] for _ in range(repeats)]
        per_size[str(n)] = {"seconds": median(times), "flops_per_s": 2 * n**3 / median(times)}
    best = max(per_size, key=lambda n: per_size[n]["flops_per_s"])
    return {
        "method": f"median of {repeats} jitted float32 jnp.dot(n x n, n x n), best size",
        "flops_per_s": per_size[best]["flops_per_s"],
        "best_size": int(best),
        "per_size": per_size,
    }


class Matmul(Program):
    """One float32 ``jnp.dot`` of two ``n x n`` matrices; its "steps" are its FLOPs."""

    def __init__(self, n: int):
        super().__init__()
        self.a, self.b = _square(n)
        self.compiled, self.compile_s = compile_ahead(jnp.dot, self.a, self.b)
        self.memory = None
        self.steps_per_call = 2 * n**3

    def _call(self):
        return self.compiled(self.a, self.b)
