"""The design card's command, ``python -m experiments.sweep --penalty cim --kernel biweight``,
learns: a subprocess at a reduced budget, every seed far above an untrained policy."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

#: An untrained inverted_pendulum policy balances for 5 to 70 steps; the squared biweight
#: CIM reached 990-1000 on both seeds by 300k steps (docs/RESULTS.md).
THRESHOLD = 500.0


@pytest.mark.slow  # a real 350k-step run of two seeds: about two minutes
def test_the_design_cards_command_learns(tmp_path):
    out = tmp_path / "card"
    cmd = [sys.executable, "-m", "experiments.sweep", "--penalty", "cim", "--kernel"]
    cmd += ["biweight", "--total-steps", "350000", "--no-progress", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "has not moved" not in done.stdout  # the frozen-policy note
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["penalty"] for r in rows} == {"cim"} and {r["kernel"] for r in rows} == {"biweight"}
    finals = {}
    for r in rows:
        if r["eval_return"]:
            finals[int(r["seed"])] = float(r["eval_return"])  # rows are in update order
    assert sorted(finals) == [0, 1]
    assert min(finals.values()) >= THRESHOLD, finals
    kl = np.array([float(r["approx_kl"]) for r in rows])
    assert np.median(kl) > 1e-4  # the policy moves at every stage, not once
