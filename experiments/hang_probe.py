"""Reproduce the XLA CPU hangs on demand and compare XLA settings against them.

Examples::

    python -m experiments.hang_probe --program brax --arms default eigen-off --tries 12 \\
        --timeout 300 --out runs/hang-brax
    python -m experiments.hang_probe --program envpool-init --tries 12 --timeout 120 \\
        --out runs/hang-envpool
    python -m experiments.hang_probe --program brax --arms eigen-off --tries 30 --soak \\
        --out runs/soak-brax

Each try is one fresh subprocess (``--child``) that runs one program and prints
``done <seconds>``; a try that has not finished within ``--timeout`` seconds is a hang:
its native stacks (``py-spy dump --native``, then gdb's ``thread apply all bt``, where
installed; the first ``--max-stacks`` hung tries of each arm) are written to
``<out>/stacks-<try>-<arm>.txt`` and it is killed. Tries alternate between the arms
(try ``i`` runs arm ``i mod len(arms)``), so a change of machine load falls on every arm
alike. Each try prints one line; the summary gives, per arm, the tries, hangs and
failures, and with two arms Fisher's exact test of hangs against passes
(``scipy.stats.fisher_exact``). ``<out>/hangs.json`` holds the counts and every try's
record, rewritten after each try.

Programs (each the condition one hang was met in, on jax 0.10.2's CPU runtime):

* ``brax``: the seed-vmapped training step of ``experiments.scheduler_probe`` (16 seeds x
  64 inverted_pendulum envs), ``--calls`` calls, with XLA's concurrency-optimised
  scheduler on for the whole process (XLA's own default);
* ``envpool-init``: the seed-vmapped init of the envpool runner as it was before its init
  mapped the rows: BipedalWalker-v3's ``tuned`` preset, 5 seeds, one ``jax.vmap``-ed
  ``init_learner`` program, with the scheduler off for the process (as every
  ``experiments`` script sets it);
* ``repro``: the jax-only program of ``experiments/repro/xla_cpu_hang.py``.

Arms set ``XLA_FLAGS`` of the child, on top of the program's own flags: ``default``
nothing more, ``eigen-off`` ``--xla_cpu_multi_thread_eigen=false``. ``eigen-off-jit``
gives the option to the program's ``jax.jit`` as ``compiler_options`` instead (the brax
and repro programs only). ``lax-map`` changes the program, not a flag: the seeds one
after another with ``jax.lax.map``, so that no QR has a batch (for brax and envpool-init,
the runners' own ``cimppo_jax.ppo.rows.map_rows``). ``final`` is the program as the
runners now run it: mapped seeds under the library's own XLA setting (the scheduler off,
``experiments/__init__.py``), not the program's condition: the soak.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time

SCHEDULER = "xla_cpu_enable_concurrency_optimized_scheduler"
EIGEN = "xla_cpu_multi_thread_eigen"

#: The process-wide flags of each program: the condition its hang was met in.
PROGRAM_FLAGS = {
    "brax": f"--{SCHEDULER}=true",
    "envpool-init": f"--{SCHEDULER}=false",
    "repro": f"--{SCHEDULER}=true",
}
ARM_FLAGS = {
    "default": "",
    "eigen-off": f"--{EIGEN}=false",
    "eigen-off-jit": "",
    "lax-map": "",
    "final": "",
}
#: The arms whose child maps the seeds one after another instead of vmapping them.
MAPPED_ARMS = ("lax-map", "final")


def _brax(calls: int, jit_options: dict | None, lax_map: bool) -> None:
    if jit_options:  # the probe's own step, given the option per program
        import jax

        jit = jax.jit
        jax.jit = lambda f, **kw: jit(f, **{**kw, "compiler_options": jit_options})
    from experiments.scheduler_probe import probe

    probe("library", calls, lax_map)  # XLA_FLAGS names the scheduler, or the library does


def _envpool_init(seeds: int, lax_map: bool) -> None:
    import functools

    import jax
    import jax.numpy as jnp

    from cimppo_jax.envpool import envpool_config
    from cimppo_jax.envpool.envs import pool_spec
    from cimppo_jax.envpool.trainer import EnvpoolTrainState
    from cimppo_jax.gym.presets import make_config
    from cimppo_jax.ppo.agent import make_network
    from cimppo_jax.ppo.rows import map_rows, seed_keys
    from cimppo_jax.ppo.update import init_learner

    config = envpool_config(make_config("tuned", "BipedalWalker-v3", "cim"))
    spec = pool_spec(config.env, config.max_episode_steps)  # as the runner: a pool opened
    network = make_network(config.ppo, spec.action_dim)

    @functools.partial(jax.jit, static_argnums=(2, 3))
    def init(hparams, keys, num_envs, num_updates):
        def one(key, hparams):
            learner = init_learner(
                network, config.ppo, hparams, spec.obs_size, key,
                num_envs=num_envs, num_updates=num_updates,
            )  # fmt: skip
            return EnvpoolTrainState(learner, jnp.zeros((), jnp.int32))

        if lax_map:
            return map_rows(one, keys, hparams, stacked=False)
        return jax.vmap(one, in_axes=(0, None))(keys, hparams)

    start = time.perf_counter()
    keys = seed_keys(range(seeds))
    state = init(config.hparams, keys, config.num_envs, config.num_updates)
    jax.block_until_ready(state)
    print(f"done {time.perf_counter() - start:.2f}", flush=True)


def _repro(calls: int, seeds: int, jit_options: dict | None, lax_map: bool) -> None:
    from experiments.repro.xla_cpu_hang import main as repro

    repro(seeds=seeds, calls=calls, compiler_options=jit_options, lax_map=lax_map)


def _envpool_child(calls: int, seeds: int, jit_options: dict | None, lax_map: bool) -> None:
    if jit_options:
        raise SystemExit("envpool-init: eigen-off-jit is not implemented")
    _envpool_init(seeds, lax_map)


#: ``{program: child(calls, seeds, jit_options, lax_map)}``.
CHILDREN = {
    "brax": lambda calls, seeds, jit_options, lax_map: _brax(calls, jit_options, lax_map),
    "envpool-init": _envpool_child,
    "repro": _repro,
}


def child(
    program: str, calls: int, seeds: int, jit_options: dict | None, lax_map: bool = False
) -> None:
    CHILDREN[program](calls, seeds, jit_options, lax_map)


def arm_env(program: str, arm: str) -> dict:
    if arm == "final":  # no condition: the library's own setting (experiments/__init__.py)
        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        return {**env, "PYTHONUNBUFFERED": "1"}
    flags = f"{PROGRAM_FLAGS[program]} {ARM_FLAGS[arm]}".strip()
    return {**os.environ, "XLA_FLAGS": flags, "PYTHONUNBUFFERED": "1"}


def _dump_stacks(pid: int, path: str) -> bool:
    """The native stacks of ``pid`` into ``path``: ``py-spy dump --native`` (the threads
    that run Python) then ``gdb``'s ``thread apply all bt`` (every thread, XLA's pools
    included), each where installed; whether either wrote."""
    tools = [
        ["py-spy", "dump", "--native", "--pid", str(pid)],
        ["gdb", "-p", str(pid), "-batch", "-ex", "thread apply all bt"],
    ]
    wrote = False
    with open(path, "w") as f:
        for cmd in tools:
            if not shutil.which(cmd[0]):
                continue
            f.write(f"$ {' '.join(cmd)}\n")
            f.flush()
            try:
                subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, timeout=120)
            except subprocess.TimeoutExpired:
                f.write(f"\n{cmd[0]}: timed out after 120 s\n")
            f.flush()
            wrote = True
    return wrote


def one_try(args, index: int, arm: str, stacks_taken: dict) -> dict:
    cmd = [sys.executable, "-m", "experiments.hang_probe", "--child", "--program", args.program,
           "--calls", str(args.calls), "--seeds", str(args.seeds)]  # fmt: skip
    if arm == "eigen-off-jit":
        cmd.append("--eigen-off-jit")
    elif arm in MAPPED_ARMS:
        cmd.append("--lax-map")
    log = os.path.join(args.out, f"try-{index:03d}-{arm}.log")
    start = time.perf_counter()
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT,
                                env=arm_env(args.program, arm), start_new_session=True)  # fmt: skip
        try:
            rc = proc.wait(timeout=args.timeout)
            outcome = "pass" if rc == 0 else "fail"
            stacks = None
        except subprocess.TimeoutExpired:
            outcome, rc = "hang", None
            stacks = os.path.join(args.out, f"stacks-{index:03d}-{arm}.txt")
            if stacks_taken.get(arm, 0) >= args.max_stacks or not _dump_stacks(proc.pid, stacks):
                stacks = None
            else:
                stacks_taken[arm] = stacks_taken.get(arm, 0) + 1
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    seconds = time.perf_counter() - start
    with open(log) as f:
        tail = f.read().strip().splitlines()
    done = [float(line.split()[-1]) for line in tail if line.startswith("done ")]
    return {
        "try": index,
        "arm": arm,
        "outcome": outcome,
        "returncode": rc,
        "wall_s": round(seconds, 1),
        "program_s": done[-1] if done else None,
        "last_line": tail[-1] if tail else "",
        "stacks": stacks,
        "load": round(os.getloadavg()[0], 2),
    }


def summarise(records: list[dict], arms: list[str]) -> dict:
    counts = {
        arm: {k: sum(r["arm"] == arm and r["outcome"] == k for r in records)
              for k in ("pass", "hang", "fail")}
        for arm in arms
    }  # fmt: skip
    out = {"counts": counts}
    if len(arms) == 2:
        from scipy.stats import fisher_exact

        table = [[counts[a]["hang"], counts[a]["pass"]] for a in arms]
        out["fisher_table_hang_pass"] = table
        out["fisher_p_two_sided"] = float(fisher_exact(table)[1])
    return out


def campaign(args) -> dict:
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "hangs.json")
    import jax

    meta = {
        "program": args.program,
        "arms": args.arms,
        "timeout_s": args.timeout,
        "calls": args.calls,
        "seeds": args.seeds,
        "jax": jax.__version__,
        "xla_flags": {a: arm_env(args.program, a).get("XLA_FLAGS", "library's") for a in args.arms},
    }
    records, stacks_taken = [], {}
    for i in range(args.tries):
        arm = args.arms[i % len(args.arms)]
        r = one_try(args, i, arm, stacks_taken)
        records.append(r)
        print(f"try {i} {arm}: {r['outcome']} {r['wall_s']} s (program {r['program_s']} s, "
              f"load {r['load']}) {r['last_line']!r}", flush=True)  # fmt: skip
        result = {**meta, **summarise(records, args.arms), "tries": records}
        with open(path + ".tmp", "w") as f:
            json.dump(result, f, indent=1)
        os.replace(path + ".tmp", path)
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.hang_probe",
        description=__doc__.split("\n")[0],
        allow_abbrev=False,
    )
    p.add_argument("--program", choices=sorted(PROGRAM_FLAGS), default="brax")
    p.add_argument("--arms", nargs="+", choices=sorted(ARM_FLAGS), default=["default", "eigen-off"])
    p.add_argument("--tries", type=int, default=12, help="in all, alternating the arms")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds before a try hangs")
    p.add_argument("--calls", type=int, default=50, help="brax, repro: calls of the step")
    p.add_argument("--seeds", type=int, default=5, help="envpool-init, repro: vmapped seeds")
    p.add_argument("--max-stacks", type=int, default=2, help="hung tries dumped per arm")
    p.add_argument("--out", help="directory of the logs, stacks and hangs.json")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--eigen-off-jit", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--lax-map", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        options = {EIGEN: False} if args.eigen_off_jit else None
        child(args.program, args.calls, args.seeds, options, args.lax_map)
        return 0
    if not args.out:
        p.error("--out is required")
    if args.tries < 1 or args.timeout <= 0:
        p.error(f"--tries must be >= 1 and --timeout > 0, got {args.tries} and {args.timeout}")
    result = campaign(args)
    print(json.dumps({k: result[k] for k in result if k != "tries"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
