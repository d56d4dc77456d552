"""Timing: ahead-of-time compilation, programs timed call by call, interleaved rounds.

Every figure is the median of ``repeats`` timed calls after one untimed warm-up call;
compared programs run interleaved (A, B, A, B, ..., the order rotating every round) so that
each pair shares the machine's state of its moment (see docs/BENCHMARKS.md, "Method").
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence

import jax

from experiments.bench.stats import median


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def timed(fn: Callable, *args):
    """``(result, seconds)`` of ``fn(*args)``, waiting for every output array."""
    t0 = time.perf_counter()
    out = fn(*args)
    jax.block_until_ready(out)
    return out, time.perf_counter() - t0


def compile_ahead(fn, *args, donate=()):
    """``(compiled, seconds)``: ``jit(fn).lower(*args).compile()``, the compile time we report."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn, donate_argnums=donate).lower(*args).compile()
    return compiled, time.perf_counter() - t0


class Program:
    """A compiled program timed call by call.

    ``run()`` makes one call, waits for its outputs, and returns env steps per second of
    wall-clock time. It also records the call's process CPU time (all threads): on a shared
    machine, steps per CPU-second is the steadier figure (see docs/BENCHMARKS.md).
    Subclasses set ``steps_per_call``, ``compile_s`` and ``memory`` and define ``_call``.
    """

    steps_per_call: int
    compile_s: float
    memory: dict | None

    def __init__(self):
        self.wall_s: list[float] = []
        self.cpu_s: list[float] = []

    def _call(self):
        raise NotImplementedError

    def run(self) -> float:
        c0, t0 = time.process_time(), time.perf_counter()
        jax.block_until_ready(self._call())
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        self.wall_s.append(wall)
        self.cpu_s.append(cpu)
        return self.steps_per_call / wall

    def cpu_rates(self, repeats: int) -> list[float]:
        """Steps per CPU-second of the last ``repeats`` calls."""
        return [self.steps_per_call / c for c in self.cpu_s[-repeats:]]

    def info(self, repeats: int) -> dict:
        cpu = self.cpu_s[-repeats:]
        return {
            "steps_per_cpu_s": median(self.cpu_rates(repeats)),
            "cpu_s_repeats": cpu,
            "compile_s": self.compile_s,
            "memory": self.memory,
        }


def with_cpu(fn: Callable[[], float], store: list) -> Callable[[], float]:
    """``fn`` that also appends the process CPU time of each call to ``store``."""

    def call():
        c0 = time.process_time()
        out = fn()
        store.append(time.process_time() - c0)
        return out

    return call


def interleaved(programs: dict[str, Callable[[], float]], repeats: int) -> dict[str, list]:
    """One untimed warm-up call each, then ``repeats`` rounds, the order rotating per round."""
    names = list(programs)
    for name in names:
        programs[name]()
    out = {name: [] for name in names}
    for r in range(repeats):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            out[name].append(programs[name]())
    return out


def summary(sps: Sequence[float], program: Program | None = None, **extra) -> dict:
    """A run's figures: median steps/s, its repeats, and the program's CPU time and costs."""
    out = {"steps_per_s": median(sps), "steps_per_s_repeats": list(sps)}
    if program is not None:
        out.update(program.info(len(sps)))
    out.update(extra)
    return out
