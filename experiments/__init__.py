"""Experiment scripts, run from the repository root as ``python -m experiments.<name>``.

Not installed with the package and imported by nothing in it: the statistics, results and
plots they use are :mod:`cimppo_jax.analysis`.
"""
