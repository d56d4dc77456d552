"""``python -m experiments.fair_comparison``: the command line of :mod:`experiments.fair`
(its documentation), kept at this path because the committed plans name it."""

import sys

from experiments.fair.cli import main

if __name__ == "__main__":
    sys.exit(main())
