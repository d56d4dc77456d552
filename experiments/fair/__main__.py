"""``python -m experiments.fair``: the same as ``python -m experiments.fair_comparison``."""

import sys

from experiments.fair.cli import main

sys.exit(main())
