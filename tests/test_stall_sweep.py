"""The watchdog the hard way: ``python -m experiments.sweep`` in a subprocess on every
backend, a stall injected into its compiled chunk, detected in time, and resumed.

The stall (:data:`~cimppo_jax.runs.watchdog.STALL_ENV`) is a compiled program whose
``jax.pure_callback`` sleeps an hour: the main thread waits inside XLA as in a real hang.
The floor (300 s) covers a cold compilation on a busy machine; the stalled chunk has a
measured rate, so it is allowed the minimum, 60 s.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import subprocess
import sys
import time

import jax
import pytest
from test_runs_loop import plain

from cimppo_jax.runs import read_rows
from cimppo_jax.runs.watchdog import STALL_ENV, STALL_EXIT_CODE, STALL_MIN_SECONDS, stall_reports
from experiments import sweep

pytestmark = pytest.mark.slow  # end to end: subprocesses, whole runs (CI: -m slow)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = [
    *("--penalty", "clip", "--seeds", "2", "--chunk-updates", "1"),
    *("--checkpoint-interval", "0", "--no-progress"),  # a checkpoint after every chunk
]
#: Six updates each, the smallest configs the other tests run.
ARGV = {
    "brax": [
        *("--env", "inverted_pendulum", "--num-envs", "8", "--unroll-length", "8"),
        *("--num-minibatches", "2", "--total-steps", "384", "--num-eval-envs", "2"),
    ],
    "gym": [
        *("--env", "Pendulum-v1", "--preset", "paper", "--total-steps", "192"),
        *("--eval-episodes", "1", "--max-episode-steps", "50"),
    ],
    "envpool": [
        *("--env", "Pendulum-v1", "--backend", "envpool", "--num-envs", "2"),
        *("--unroll-length", "16", "--num-minibatches", "2", "--total-steps", "192"),
        *("--eval-episodes", "1", "--max-episode-steps", "50"),
    ],
}
STALL_AT = 4  # the chunk of update 4: chunks 2 and 3 measured the rate
FLOOR = "300"


def sweep_child(argv, env=None, timeout=900):
    """``python -m experiments.sweep argv`` with this suite's compilation cache."""
    env = dict(
        os.environ,
        **(env or {}),
        JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir,
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
    )
    t0 = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "experiments.sweep", *argv],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return done, time.monotonic() - t0


def keys(rows):
    return [(int(r["seed"]), int(r["update"])) for r in rows]


@pytest.mark.parametrize("backend", list(ARGV))
def test_a_stall_on_every_backend_is_caught_in_time_and_resumes(tmp_path, backend):
    if backend == "envpool":
        pytest.importorskip("envpool")
    out = tmp_path / "stalled"
    argv = [*ARGV[backend], *SMALL, "--stall-timeout", FLOOR, "--out", str(out)]
    done, took = sweep_child(argv, env={STALL_ENV: str(STALL_AT)})
    assert done.returncode == STALL_EXIT_CODE, (done.stdout[-2000:], done.stderr[-3000:])
    (path,) = stall_reports(out)
    (line,) = [x for x in done.stdout.splitlines() if x.startswith("stalled:")]
    assert f"the chunk of updates {STALL_AT}-{STALL_AT}" in line and path in line
    assert (
        f"rerun with --resume to continue from the last checkpoint (update {STALL_AT - 1})" in line
    )
    text = open(path).read()
    allowed = float(re.search(r"^seconds: \d+ \(allowed (\d+)\)$", text, re.M)[1])
    waited = float(re.search(r"^seconds: (\d+) ", text, re.M)[1])
    assert allowed == STALL_MIN_SECONDS and allowed <= waited < allowed + 15, text[:400]
    assert "injected_stall" in text and "in sleep" in text  # the main thread, in the callback
    assert "native stacks" in text
    rows = read_rows(out / "metrics.csv")
    assert keys(rows) == [(s, u) for u in range(1, STALL_AT) for s in (0, 1)]
    # the same command with --resume finishes it
    done, _ = sweep_child([*argv, "--resume"])
    assert done.returncode == 0, done.stderr[-3000:]
    resumed = read_rows(out / "metrics.csv")
    assert keys(resumed) == [(s, u) for u in range(1, 7) for s in (0, 1)]
    # an uninterrupted run (here, in-process)
    ref = tmp_path / "reference"
    with contextlib.redirect_stdout(io.StringIO()):
        assert sweep.main([*ARGV[backend], *SMALL, "--out", str(ref)]) == 0
    reference = read_rows(ref / "metrics.csv")
    if backend == "brax":  # the whole state is checkpointed: bit for bit
        assert plain(resumed) == plain(reference)
    else:  # the envs restart on resume (RELIABILITY.md): the rows before it are the same
        before = 2 * (STALL_AT - 1)
        assert plain(resumed[:before]) == plain(reference[:before])
    assert took < 600, took
