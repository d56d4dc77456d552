"""The main job's time: ``python -m experiments.sweep`` as a new user runs it, timed.

Each try runs the command in a fresh process with an empty compilation cache
(``CIMPPO_XLA_CACHE`` pointed at a new folder) and a new ``--out``, and records its wall
time, its CPU time (user + sys of the process and its children) and every seed's final
return from its ``summary.json``. Variants (extra flags, e.g. ``--separate-programs``) are
interleaved try by try, so a ratio compares runs made side by side on the same machine::

    python -m experiments.main_job_time --tries 2 --variant= --variant=--separate-programs

Prints a table and writes ``--out``/``main_job_time.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import resource
import shlex
import statistics
import subprocess
import sys
import tempfile
import time


def _cpu_children() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def one_try(flags: list[str], work: str) -> dict:
    """One run of the main job with ``flags``: wall and CPU seconds, per-seed finals."""
    out = tempfile.mkdtemp(prefix="run-", dir=work)
    os.rmdir(out)  # the sweep creates it
    cache = tempfile.mkdtemp(prefix="xla-cache-", dir=work)
    cmd = [sys.executable, "-m", "experiments.sweep", "--out", out, "--no-progress", *flags]
    env = dict(os.environ, CIMPPO_XLA_CACHE=cache)
    cpu0, t0 = _cpu_children(), time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _cpu_children() - cpu0
    if proc.returncode:
        raise SystemExit(f"{shlex.join(cmd)} exited {proc.returncode}:\n{proc.stderr[-2000:]}")
    with open(os.path.join(out, "summary.json")) as f:
        cells = json.load(f)  # one entry per run
    finals = {c["penalty"]: c["final_return_per_seed"] for c in cells}
    return {"wall_s": wall, "cpu_s": cpu, "finals": finals}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    p.add_argument("--tries", type=int, default=1, help="runs of each variant (default 1)")
    p.add_argument(
        "--variant",
        action="append",
        metavar="FLAGS",
        help='extra sweep flags of one variant ("" is the plain command); repeatable',
    )
    p.add_argument("--out", default="runs/main_job_time", help="where the JSON goes")
    args = p.parse_args(argv)
    if args.tries < 1:
        p.error(f"--tries must be >= 1, got {args.tries}")
    variants = args.variant or [""]
    os.makedirs(args.out, exist_ok=True)
    results = {v: [] for v in variants}
    with tempfile.TemporaryDirectory(prefix="main-job-") as work:
        for t in range(args.tries):
            for v in variants:
                r = one_try(shlex.split(v), work)
                results[v].append(r)
                low = min(x for seeds in r["finals"].values() for x in seeds)
                print(
                    f"try {t + 1}/{args.tries} [{v or 'plain'}]: {r['wall_s']:.1f} s wall, "
                    f"{r['cpu_s']:.1f} s CPU, lowest final return {low:.1f}",
                    flush=True,
                )
    print(f"\n{'variant':<24} {'wall s (median)':>16} {'CPU s (median)':>15}  every seed")
    for v, rs in results.items():
        wall = statistics.median(r["wall_s"] for r in rs)
        cpu = statistics.median(r["cpu_s"] for r in rs)
        low = min(x for r in rs for seeds in r["finals"].values() for x in seeds)
        print(f"{v or 'plain':<24} {wall:>16.1f} {cpu:>15.1f}  >= {low:.1f}")
    record = {
        "created": datetime.datetime.now().isoformat(timespec="seconds"),
        "command": shlex.join(["python -m experiments.main_job_time", *(argv or sys.argv[1:])]),
        "cpus": os.cpu_count(),
        "results": results,
    }
    path = os.path.join(args.out, "main_job_time.json")
    with open(path, "w") as f:
        json.dump(record, f, indent=1)
    print(f"\nwritten {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
