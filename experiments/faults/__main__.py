"""``python -m experiments.faults``."""

import sys

from experiments.faults.cli import main

sys.exit(main())
