"""MJX against Brax's ``generalized`` pipeline for every Brax preset: speed and learning.

Examples::

    python -m experiments.backend_check --part speed                  # every preset env
    python -m experiments.backend_check --part learn --env inverted_pendulum --seeds 3

``speed``: the preset's fused training step (rollout + update, clip penalty, one seed, the
preset's env count and unroll) compiled once per backend, then timed call by call with the
backends interleaved; env steps/s is the median over calls, and the ratio the median of
pair-by-pair ratios. ``learn``: the preset's sweep on each backend (same seeds, same
budget; clip by default), its final deterministic evaluation return per seed, and a paired
t interval of mjx minus generalized over seeds. Results go to ``--out`` as JSON (one file
per part, env and backend pair), read back by ``--report``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

COMPARED_BACKENDS = ("generalized", "mjx")


def _preset_envs():
    from cimppo_jax.brax.presets import PRESETS

    return list(PRESETS)


def speed(env: str, calls: int) -> dict:
    import jax
    import numpy as np

    from cimppo_jax import PenaltyConfig
    from cimppo_jax.brax.mesh import make_mesh
    from cimppo_jax.brax.presets import brax_config
    from cimppo_jax.brax.runner import _programs

    programs, compile_s = {}, {}
    for backend in COMPARED_BACKENDS:
        config = brax_config(env, PenaltyConfig(penalty="clip"), backend=backend)
        init, chunk_of, _ = _programs(config, 1, make_mesh(None), "envs")
        keys = np.asarray(jax.random.PRNGKey(0))[None]
        state = init(keys, config.hparams)
        start = time.perf_counter()
        state, m = chunk_of(1)(state, config.hparams)
        jax.block_until_ready(m)
        compile_s[backend] = time.perf_counter() - start
        programs[backend] = [chunk_of(1), state, config]
    times = {b: [] for b in COMPARED_BACKENDS}
    for i in range(calls):
        for b in COMPARED_BACKENDS if i % 2 == 0 else COMPARED_BACKENDS[::-1]:
            program, state, config = programs[b]
            start = time.perf_counter()
            state, m = program(state, config.hparams)
            jax.block_until_ready(m)
            times[b].append(time.perf_counter() - start)
            programs[b][1] = state
        print(f"  {env} call {i + 1}/{calls}", {b: round(times[b][-1], 3) for b in times})
    steps = programs[COMPARED_BACKENDS[0]][2].steps_per_update
    ratios = [g / m for g, m in zip(times["generalized"], times["mjx"], strict=True)]
    return {
        "env": env,
        "steps_per_update": steps,
        "calls": calls,
        "steps_per_s": {b: steps / statistics.median(times[b]) for b in COMPARED_BACKENDS},
        "first_call_s": compile_s,
        "mjx_over_generalized": statistics.median(ratios),
    }


def learn(env: str, seeds: int, total_steps: int | None, penalty: str, out: str) -> dict:
    import numpy as np

    from cimppo_jax import analysis
    from cimppo_jax.analysis.stats import difference
    from experiments import sweep

    finals = {}
    for backend in COMPARED_BACKENDS:
        run_dir = os.path.join(out, f"learn-{env}-{backend}")
        spec = sweep.SweepSpec(
            env=[env],
            penalty=[penalty],
            seeds=seeds,
            out=run_dir,
            brax_backend=backend,
            no_progress=True,
            total_steps=total_steps or None,
            resume=os.path.exists(os.path.join(run_dir, "config.json")),
        )
        sweep.run_sweep(spec)
        last = {}  # seed -> the return of its last deterministic evaluation
        for r in analysis.read_rows(run_dir):
            value = r.get("eval_return")
            if value not in (None, "") and np.isfinite(float(value)):
                last[int(r["seed"])] = float(value)
        finals[backend] = last
    d = difference(finals["mjx"], finals["generalized"])
    return {
        "env": env,
        "penalty": penalty,
        "total_steps": total_steps,
        "final": {b: {str(s): v for s, v in f.items()} for b, f in finals.items()},
        "mean": {b: float(np.mean(list(f.values()))) for b, f in finals.items()},
        "mjx_minus_generalized": d,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.backend_check",
        description=__doc__.split("\n")[0],
        allow_abbrev=False,
    )
    p.add_argument("--part", choices=["speed", "learn"], default="speed")
    p.add_argument("--env", nargs="+", default=None, help="default: every preset env")
    p.add_argument("--calls", type=int, default=5, help="timed calls per backend (speed)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per backend (learn)")
    p.add_argument("--total-steps", type=int, default=None, help="(learn) default: the preset's")
    p.add_argument("--penalty", default="clip")
    p.add_argument("--out", default="runs/backend_check")
    args = p.parse_args(argv)
    envs = args.env or _preset_envs()
    unknown = [e for e in envs if e not in _preset_envs()]
    if unknown:
        p.error(f"unknown preset env {unknown[0]!r}; valid choices are {_preset_envs()}")
    if args.calls < 1 or args.seeds < 2:
        p.error(f"--calls must be >= 1 and --seeds >= 2, got {args.calls} and {args.seeds}")
    os.makedirs(args.out, exist_ok=True)
    for env in envs:
        if args.part == "speed":
            result = speed(env, args.calls)
        else:
            result = learn(env, args.seeds, args.total_steps, args.penalty, args.out)
        path = os.path.join(args.out, f"{args.part}-{env}.json")
        with open(path + ".tmp", "w") as f:
            json.dump(result, f, indent=1)
        os.replace(path + ".tmp", path)
        print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
