"""Paired timing of one update lever: ``make_update`` keyword arguments, A against B.

``python -m experiments.update_levers --shape "envpool BipedalWalker-v3 32x256" --arm
flat_adam=False --repeats 30`` compiles the bench's update of that shape (see
:mod:`experiments.bench.update`; ``--list`` prints the shapes) once with the defaults and
once with the arm's keyword arguments, calls them alternately (A B B A A B ...) and prints
the median of the pair-by-pair time ratios ``arm / default`` by wall clock and CPU time.
"""

from __future__ import annotations

import argparse
import ast

from experiments.bench.settings import quick_sizes
from experiments.bench.stats import median, pair_ratios
from experiments.bench.timing import interleaved
from experiments.bench.update import UpdateProgram, update_shapes


def parse_kwargs(pairs) -> dict:
    """``["flat_adam=False"]`` -> ``{"flat_adam": False}`` (values as Python literals)."""
    out = {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        out[name] = ast.literal_eval(value)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m experiments.update_levers")
    p.add_argument("--shape", default="envpool BipedalWalker-v3 32x256")
    p.add_argument("--arm", nargs="*", default=["flat_adam=False"], metavar="NAME=VALUE")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--list", action="store_true", help="print the shapes and exit")
    args = p.parse_args(argv)
    shapes = {s.label: s for s in update_shapes(quick_sizes())}
    if args.list:
        print("\n".join(shapes))
        return
    shape = shapes[args.shape]
    arm = parse_kwargs(args.arm)
    progs = {"default": UpdateProgram(shape), "arm": UpdateProgram(shape, **arm)}
    interleaved({k: v.run for k, v in progs.items()}, args.repeats)
    r = args.repeats
    wall = pair_ratios(progs["arm"].wall_s[-r:], progs["default"].wall_s[-r:])
    cpu = pair_ratios(progs["arm"].cpu_s[-r:], progs["default"].cpu_s[-r:])
    print(
        f"{shape.label}: {arm} / default time, median of {r} pairs: wall {median(wall):.3f} "
        f"(range {min(wall):.2f}-{max(wall):.2f}), CPU {median(cpu):.3f}; default "
        f"{median(progs['default'].wall_s[-r:]) * 1e3:.1f} ms per update"
    )


if __name__ == "__main__":
    main()
