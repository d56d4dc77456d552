"""Evaluates the Gymnasium runs of a sweep: :mod:`experiments.evaluate` for those only.

Examples::

    python -m experiments.evaluate_gym --out runs/sweep-20250101-120000
    python -m experiments.evaluate_gym --out runs/x --env Pendulum-v1 --penalty clip \\
        --episodes 20 --video

Same flags and files as ``python -m experiments.evaluate`` (which also evaluates the
Brax runs): configs rebuilt from ``<out>/config.json``, results merged into
``<out>/evaluation.json``, GIFs in ``<out>/videos/``.
"""

from __future__ import annotations

import sys

from experiments import evaluate


def main(argv=None):
    return evaluate.main(argv, kinds=("gym",), prog="python -m experiments.evaluate_gym")


if __name__ == "__main__":
    sys.exit(main())
