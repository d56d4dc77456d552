"""XLA's concurrency-optimised CPU scheduler on a seed-vmapped training step, on and off.

Examples::

    python -m experiments.scheduler_probe --mode library --calls 200   # one process, one mode
    python -m experiments.scheduler_probe --compare --rounds 3 --calls 50 --out runs/sched.json

The program is the condition jax 0.10.2 stalled in: a training step (rollout + update) of
16 seeds x 64 inverted_pendulum envs with 64-wide layers, ``jax.vmap``-ed over the seeds,
called again and again. Like every ``experiments`` script, the process runs with the
scheduler off (:func:`cimppo_jax.compat.avoid_cpu_scheduler_stall`, called when the
package is imported); ``--mode``: ``library`` compiles the step with
:func:`cimppo_jax.compat.training_jit`, ``on`` / ``off`` give the step the option
explicitly (a per-program option overrides the process's). Prints
``done <calls> <seconds>`` when every call has returned.

``--compare`` measures what the setting costs: each round runs ``off`` then ``on`` (order
alternating) in fresh subprocesses, each with its own ``--timeout`` (a stalled process is
killed and counted as stalled), and reports the per-call seconds of each, their ratio per
round and the median ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time


def probe(mode: str, calls: int, lax_map: bool = False) -> float:
    import jax

    from cimppo_jax.brax.trainer import TrainConfig, init_train_state, make_train_step
    from cimppo_jax.compat import (
        SCHEDULER_OPTION,
        IncompatibleVersionsError,
        check_brax_backend,
        training_jit,
    )
    from cimppo_jax.ppo.config import PPOConfig

    try:  # the stall was seen on Brax's generalized pipeline; mjx where that cannot load
        check_brax_backend("generalized")
        backend = "generalized"
    except IncompatibleVersionsError:
        backend = "mjx"
    config = TrainConfig(
        env="inverted_pendulum",
        backend=backend,
        num_envs=64,
        unroll_length=8,
        total_steps=64 * 8 * 1000,
        ppo=PPOConfig(num_minibatches=4, num_epochs=2),
    )
    step = make_train_step(config)
    one_step = jax.vmap(lambda s: step(s, config.hparams))
    if mode == "library":
        program = training_jit(one_step)
    else:
        program = jax.jit(one_step, compiler_options={SCHEDULER_OPTION: mode == "on"})
    keys = jax.random.split(jax.random.PRNGKey(0), 16)
    if lax_map:  # the runner's init: the seeds one after another (no batched QR)
        state = jax.jit(lambda k: jax.lax.map(lambda key: init_train_state(config, key), k))(keys)
    else:
        state = jax.jit(jax.vmap(lambda k: init_train_state(config, k)))(keys)
    state, metrics = program(state)  # compiles: not timed
    jax.block_until_ready(metrics)
    start = time.perf_counter()
    for i in range(calls):
        state, metrics = program(state)
        jax.block_until_ready(metrics)
        if (i + 1) % 10 == 0:
            print(f"call {i + 1} {time.perf_counter() - start:.1f}", flush=True)
    seconds = time.perf_counter() - start
    print(f"done {calls} {seconds:.2f}", flush=True)
    return seconds


def _subprocess(mode: str, calls: int, timeout: float) -> float | None:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    cmd = [sys.executable, "-m", "experiments.scheduler_probe", "--mode", mode]
    try:
        out = subprocess.run(
            [*cmd, "--calls", str(calls)],
            capture_output=True,
            text=True,
            env=env,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return None
    if out.returncode != 0:
        raise RuntimeError(f"{mode}: {out.stderr.strip().splitlines()[-1]}")
    return float(out.stdout.split()[-1]) / calls


def compare(rounds: int, calls: int, timeout: float) -> dict:
    per_call = {"off": [], "on": []}
    for r in range(rounds):
        for mode in ("off", "on") if r % 2 == 0 else ("on", "off"):
            per_call[mode].append(_subprocess(mode, calls, timeout))
            print(f"round {r + 1} {mode}: {per_call[mode][-1]} s per call", flush=True)
    ratios = [
        off / on
        for off, on in zip(per_call["off"], per_call["on"], strict=True)
        if off is not None and on is not None
    ]
    import jax

    return {
        "jax": jax.__version__,
        "calls": calls,
        "timeout_s": timeout,
        "seconds_per_call": per_call,
        "stalled": {m: sum(v is None for v in vs) for m, vs in per_call.items()},
        "off_over_on_time": ratios,
        "median_off_over_on_time": statistics.median(ratios) if ratios else None,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.scheduler_probe",
        description=__doc__.split("\n")[0],
        allow_abbrev=False,
    )
    p.add_argument("--mode", choices=["library", "on", "off"], default="library")
    p.add_argument("--calls", type=int, default=200)
    p.add_argument("--compare", action="store_true")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per subprocess")
    p.add_argument("--out", default=None, help="--compare: JSON file of the figures")
    args = p.parse_args(argv)
    if args.calls < 1 or args.rounds < 1:
        p.error(f"--calls and --rounds must be >= 1, got {args.calls} and {args.rounds}")
    if not args.compare:
        probe(args.mode, args.calls)
        return 0
    if args.out and os.path.exists(args.out):
        p.error(f"--out {args.out!r} exists; choose another")
    result = compare(args.rounds, args.calls, args.timeout)
    print(json.dumps(result))
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
