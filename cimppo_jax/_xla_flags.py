"""An XLA flag that must be set before the first CPU compile (the package imports this first)."""

import os


def _avoid_xla_cpu_scheduler_hang():
    # jax 0.10's XLA CPU backend can hang for good (all threads idle) in a vmapped training
    # program with 64-wide layers when its concurrency-optimised scheduler is on: measured
    # here, a seed-vmapped `train` hangs within seconds, and runs 3000 calls with the
    # scheduler off. The flag only affects CPU compiles and must be set before the first
    # one; a user's own XLA_FLAGS setting of it wins.
    flag = "--xla_cpu_enable_concurrency_optimized_scheduler"
    flags = os.environ.get("XLA_FLAGS", "")
    if flag not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {flag}=false".strip()


_avoid_xla_cpu_scheduler_hang()
