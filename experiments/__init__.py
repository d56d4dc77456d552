"""Experiment scripts, run from the repository root as ``python -m experiments.<name>``.

Not installed with the package and imported by nothing in it: the statistics, results and
plots they use are :mod:`cimppo_jax.analysis`.

Every script here is an entry point that trains: importing the package turns XLA's
concurrency-optimised CPU scheduler off for the process (and its children) on the jax
releases where it stalls (:func:`cimppo_jax.compat.avoid_cpu_scheduler_stall`), as Brax's
own training scripts set their XLA flags. The library itself changes no environment variable.
"""

from cimppo_jax.compat import avoid_cpu_scheduler_stall

avoid_cpu_scheduler_stall()
