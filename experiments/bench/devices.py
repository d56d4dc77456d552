"""Section ``devices``: the fused train step on 1, 2, 4 forced CPU host devices.

Each device count runs in its own subprocess (the device count is fixed when JAX starts):
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` and
``cimppo_jax.brax.runner.BraxBackend(config, seeds=(0,), devices=N)``, which splits the
seed's envs over an ``N``-device mesh (``placement="envs"``). One timed call is one
training step (``backend.advance(state, 1)``); the first call, which compiles, is timed
apart. On a CPU the forced devices share the same cores, so this measures what sharding
and its collectives cost, not a speed-up; on a multi-GPU machine the same code measures
the speed-up.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from experiments.bench import table as t
from experiments.bench.section import Context, Section
from experiments.bench.settings import Setting, Sizes
from experiments.bench.stats import median
from experiments.bench.timing import log

RESULT_PREFIX = "DEVICES_RESULT "
CHILD_TIMEOUT_S = 600


def _setting(sizes: Sizes) -> Setting:
    env, num_envs, unroll, num_minibatches = sizes.device_setting
    return Setting(env, num_envs, unroll, 1, num_minibatches=num_minibatches)


def child(
    num_devices: int, env: str, num_envs: int, unroll: int, num_minibatches: int, repeats: int
) -> dict:
    """Runs in the subprocess: compile time and per-call steps/s of one training step."""
    import jax

    from cimppo_jax.brax.runner import BraxBackend
    from experiments.bench import configs

    if jax.device_count() != num_devices:
        raise ValueError(f"expected {num_devices} devices, JAX sees {jax.device_count()}")
    s = Setting(env, num_envs, unroll, 1, num_minibatches=num_minibatches)
    config = configs.train_config(s, total_steps=s.batch * (repeats + 1))
    backend = BraxBackend(config, seeds=(0,), devices=num_devices)
    state = backend.init_state()
    t0 = time.perf_counter()
    state, _ = backend.advance(state, 1)  # metrics come back to the host: waited for
    first = time.perf_counter() - t0
    sps, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        state, _ = backend.advance(state, 1)
        jax.block_until_ready(state)
        wall = time.perf_counter() - t0
        sps.append(s.batch / wall)
        cpu.append(s.batch / (time.process_time() - c0))
    return {
        "num_devices": num_devices,
        "mesh_size": backend.mesh.size,
        "first_call_s": first,
        "steps_per_s": median(sps),
        "steps_per_s_repeats": sps,
        "steps_per_cpu_s": median(cpu),
    }


def run_child(num_devices: int, sizes: Sizes) -> dict:
    """One device count in a fresh process; its result, or ``{"error": ...}``."""
    env, num_envs, unroll, num_minibatches = sizes.device_setting
    flags = os.environ.get("XLA_FLAGS", "")
    flags = " ".join(f for f in flags.split() if "xla_force_host_platform_device_count" not in f)
    environ = {
        **os.environ,
        "XLA_FLAGS": f"{flags} --xla_force_host_platform_device_count={num_devices}".strip(),
        "JAX_PLATFORMS": "cpu",
    }
    code = (
        "import cimppo_jax, json, sys\n"
        "from experiments.bench.devices import RESULT_PREFIX, child\n"
        f"r = child({num_devices}, {env!r}, {num_envs}, {unroll}, {num_minibatches}, "
        f"{sizes.device_repeats})\n"
        "print(RESULT_PREFIX + json.dumps(r))\n"
    )
    try:
        proc = subprocess.run(
            [sys.executable, "-c", code],
            env=environ,
            capture_output=True,
            text=True,
            timeout=CHILD_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return {"num_devices": num_devices, "error": f"timed out after {CHILD_TIMEOUT_S} s"}
    for line in proc.stdout.splitlines():
        if line.startswith(RESULT_PREFIX):
            return json.loads(line[len(RESULT_PREFIX) :])
    tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    return {"num_devices": num_devices, "error": f"exit {proc.returncode}: {tail[:300]}"}


def measure(sizes: Sizes, ctx: Context | None = None) -> dict:
    """Steps/s of one fused training step per forced host-device count, one process each."""
    s = _setting(sizes)
    rows = []
    for n in sizes.device_counts:
        log(f"devices {n}: {s.env} {s.num_envs} x {s.unroll_length}, subprocess")
        row = run_child(n, sizes)
        rows.append(row)
        if "error" in row:
            log(f"  {n} devices: failed ({row['error']})")
        else:
            log(
                f"  {n} devices: {row['steps_per_s']:.0f} steps/s, "
                f"first call {row['first_call_s']:.1f} s"
            )
    base = next((r for r in rows if "error" not in r), None)
    for r in rows:
        if "error" not in r and base is not None:
            r["ratio_vs_first"] = r["steps_per_s"] / base["steps_per_s"]
    return {
        "setting": {
            "env": s.env,
            "num_envs": s.num_envs,
            "unroll_length": s.unroll_length,
            "num_minibatches": s.num_minibatches,
            "num_epochs": s.num_epochs,
        },
        "cpu_cores": os.cpu_count(),
        "rows": rows,
    }


def report(data: dict, results: dict) -> list:
    s = data["setting"]
    columns = [
        t.Column("host devices", "num_devices"),
        t.Column("steps/s", lambda r: r.get("error", r.get("steps_per_s")), t.rate),
        t.Column("vs fewest devices", "ratio_vs_first", t.ratio),
        t.Column("steps per CPU-second", "steps_per_cpu_s", t.rate),
        t.Column("first call incl. compile (s)", "first_call_s", t.seconds),
    ]
    return [
        t.Heading("6. Forced CPU host devices (fused train step)"),
        f"`{s['env']}`, {s['num_envs']} envs x {s['unroll_length']}, one seed, envs split over "
        f"the devices (`BraxBackend(config, devices=N)`), one process per count. The "
        f"devices share the machine's {data['cpu_cores']} cores, so this measures the cost of "
        "sharding and its collectives, not a speed-up. vs fewest devices: ratio of the "
        "medians (the processes run one after another, so there are no pairs).",
        t.Table(columns, data["rows"]),
    ]


SECTION = Section("devices", measure, report, shares_programs=False)
