"""``python -m experiments.bench``: see :mod:`experiments.bench`."""

from experiments.bench.cli import main

main()
