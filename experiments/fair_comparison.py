"""``python -m experiments.fair_comparison``: the fair comparison of :mod:`experiments.fair`
(its documentation), kept at this path; its names are those of :mod:`experiments.fair`."""

import sys

from experiments.fair import *  # noqa: F403
from experiments.fair.cli import main

if __name__ == "__main__":
    sys.exit(main())
