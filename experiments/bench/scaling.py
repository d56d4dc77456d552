"""Section ``scaling``: steps/s and memory against ``num_envs``; vmapped and sequential seeds."""

from __future__ import annotations

import functools
import time

import jax

from cimppo_jax.brax.trainer import TrainConfig, train
from experiments.bench import configs
from experiments.bench import table as t
from experiments.bench.memory import memory_stats
from experiments.bench.programs import FusedTrain, cached
from experiments.bench.section import Context, Section
from experiments.bench.settings import Setting, Sizes
from experiments.bench.stats import median, pair_ratios
from experiments.bench.timing import compile_ahead, interleaved, log, summary, timed, with_cpu


class SeedRuns:
    """Whole runs ``train(config, key)``: one seed per call, or ``num_seeds`` vmapped in one."""

    def __init__(self, config: TrainConfig):
        self.run = functools.partial(train, config)
        self.steps_per_seed = config.num_updates * config.steps_per_update
        self.single, self.single_compile_s = compile_ahead(self.run, jax.random.PRNGKey(0))
        self.single_memory = memory_stats(self.single)

    def vmapped(self, num_seeds: int):
        """``(compiled, compile_s, memory, keys)`` of the ``num_seeds``-seed program."""
        keys = jax.random.split(jax.random.PRNGKey(0), num_seeds)
        compiled, compile_s = compile_ahead(jax.vmap(self.run), keys)
        return compiled, compile_s, memory_stats(compiled), keys

    def sequential(self, keys) -> float:
        """Seconds to run the one-seed program once per key, one after another."""
        t0 = time.perf_counter()
        for key in keys:
            jax.block_until_ready(self.single(key))
        return time.perf_counter() - t0


#: Steps/s at the largest num_envs over steps/s at ``Sizes.scaling_reference`` envs.
TARGET_VS_REFERENCE = 0.9
#: 16 (the most) vmapped seeds over as many sequential runs of the one-seed program.
TARGET_VS_SEQUENTIAL = 1.1


def _setting(sizes: Sizes, num_envs: int, train_steps: int) -> Setting:
    return Setting(
        sizes.scaling_env,
        num_envs,
        sizes.scaling_unroll,
        train_steps,
        num_minibatches=sizes.scaling_minibatches,
        num_epochs=sizes.scaling_epochs,
    )


def _timing(seconds: list[float], steps: int, compile_s: float, memory) -> dict:
    return {
        "seconds": median(seconds),
        "seconds_repeats": seconds,
        "steps_per_s": steps / median(seconds),
        "compile_s": compile_s,
        "memory": memory,
    }


def _num_envs(sizes: Sizes, ctx: Context) -> list[dict]:
    log(f"scaling num_envs {sizes.scaling_num_envs}")
    progs = {}
    for n in sizes.scaling_num_envs:
        k = max(1, round(sizes.scaling_steps / (n * sizes.scaling_unroll)))
        s = _setting(sizes, n, k)
        progs[n] = (s, cached(ctx.cache, ("train", s, "clip"), lambda s=s: FusedTrain(s, "clip")))
        log(f"  num_envs={n}: compile {progs[n][1].compile_s:.1f} s")
    sps = interleaved({n: p.run for n, (_, p) in progs.items()}, sizes.repeats)
    base, ref = sizes.scaling_num_envs[0], sizes.scaling_reference
    largest = max(sizes.scaling_num_envs)
    rows = []
    for n, (s, p) in progs.items():
        row = {"num_envs": n, "train_steps_per_call": s.train_steps, **summary(sps[n], p)}
        row["ratio_vs_smallest"] = median(pair_ratios(sps[n], sps[base]))
        if ref in sps and n == largest and n != ref:  # no cliff left: big batches keep pace
            row["ratio_vs_reference"] = median(pair_ratios(sps[n], sps[ref]))
            cpu = pair_ratios(p.cpu_rates(sizes.repeats), progs[ref][1].cpu_rates(sizes.repeats))
            row["cpu_ratio_vs_reference"] = median(cpu)
            row["target"] = f"steps/s at {n} envs >= {TARGET_VS_REFERENCE:g}x at {ref} envs"
            row["met"] = bool(row["ratio_vs_reference"] >= TARGET_VS_REFERENCE)
            row["met_cpu_time"] = bool(row["cpu_ratio_vs_reference"] >= TARGET_VS_REFERENCE)
        rows.append(row)
        log(f"  num_envs={n}: {row['steps_per_s']:.0f} steps/s")
    return rows


def _seeds(sizes: Sizes) -> list[dict]:
    seed_setting = _setting(sizes, sizes.seed_num_envs, 1)
    config = configs.train_config(seed_setting, total_steps=sizes.seed_updates * seed_setting.batch)
    log(f"scaling seeds {sizes.seeds} x {sizes.seed_num_envs} envs, {config.num_updates} updates")
    runs = SeedRuns(config)
    rows = []
    for num in sizes.seeds:
        row = {
            "num_seeds": num,
            "num_envs_per_seed": sizes.seed_num_envs,
            "updates_per_seed": config.num_updates,
        }
        keys = jax.random.split(jax.random.PRNGKey(0), num)
        steps = num * runs.steps_per_seed
        single = (runs.single_compile_s, runs.single_memory)
        if num == 1:  # one seed: the one-seed program is the whole story
            t1 = interleaved({"sequential": lambda k=keys: runs.sequential(k)}, sizes.repeats)
            row["sequential"] = _timing(t1["sequential"], steps, *single)
            rows.append(row)
            log(f"  1 seed: {row['sequential']['seconds']:.2f} s")
            continue
        compiled, compile_s, memory, keys = runs.vmapped(num)
        cpu = {"vmapped": [], "sequential": []}
        tn = interleaved(
            {
                "vmapped": with_cpu(lambda c=compiled, k=keys: timed(c, k)[1], cpu["vmapped"]),
                "sequential": with_cpu(lambda k=keys: runs.sequential(k), cpu["sequential"]),
            },
            sizes.repeats,
        )
        speedup = pair_ratios(tn["sequential"], tn["vmapped"])
        cpu_speedup = pair_ratios(
            cpu["sequential"][-sizes.repeats :], cpu["vmapped"][-sizes.repeats :]
        )
        total_v = compile_s + median(tn["vmapped"])
        total_s = runs.single_compile_s + median(tn["sequential"])
        row.update(
            vmapped=_timing(tn["vmapped"], steps, compile_s, memory),
            sequential=_timing(tn["sequential"], steps, *single),
            # the steps/s ratio: sequential time / vmapped time, pair by pair
            ratio_vs_sequential=median(speedup),
            pair_ratios=speedup,
            cpu_ratio=median(cpu_speedup),
            including_compile={
                "vmapped_s": total_v,
                "sequential_s": total_s,
                "ratio_vs_sequential": total_s / total_v,
            },
        )
        if num == max(sizes.seeds):
            row["target"] = (
                f"{num} vmapped seeds >= {TARGET_VS_SEQUENTIAL:g}x {num} sequential runs"
            )
            row["met"] = bool(row["ratio_vs_sequential"] >= TARGET_VS_SEQUENTIAL)
            row["met_cpu_time"] = bool(row["cpu_ratio"] >= TARGET_VS_SEQUENTIAL)
        rows.append(row)
        log(
            f"  {num} seeds: vmapped {row['vmapped']['seconds']:.2f} s, sequential "
            f"{row['sequential']['seconds']:.2f} s (x{row['ratio_vs_sequential']:.2f})"
        )
    return rows


def measure(sizes: Sizes, ctx: Context) -> dict:
    """Steps/s and memory against num_envs; vmapped seeds against sequential seeds."""
    num_envs = _num_envs(sizes, ctx)
    return {"env": sizes.scaling_env, "num_envs": num_envs, "seeds": _seeds(sizes)}


def targets(data: dict) -> list[dict]:
    envs = [
        {
            "target": row["target"],
            "value": row["ratio_vs_reference"],
            "met": row["met"],
            "value_cpu_time": row["cpu_ratio_vs_reference"],
            "met_cpu_time": row["met_cpu_time"],
        }
        for row in data["num_envs"]
        if "target" in row
    ]
    seeds = [
        {
            "target": row["target"],
            "value": row["ratio_vs_sequential"],
            "met": row["met"],
            "value_cpu_time": row.get("cpu_ratio"),
            "met_cpu_time": row.get("met_cpu_time"),
        }
        for row in data["seeds"]
        if "target" in row
    ]
    return envs + seeds


def _program(row) -> str:
    """The program a seeds row measured: ``vmapped``, or ``sequential`` for one seed."""
    return "vmapped" if "vmapped" in row else "sequential"


def _vmapped_seconds(row):
    return row["vmapped"]["seconds"] if "vmapped" in row else "(one program)"


def _with_compile(row):
    """Seconds including compilation: vmapped / sequential, or the one-seed program's."""
    if "vmapped" not in row:
        seq = row["sequential"]
        return seq["compile_s"] + seq["seconds"]
    ic = row["including_compile"]
    return ic["vmapped_s"], ic["sequential_s"]


def report(data: dict, results: dict) -> list:
    num_envs = [
        t.Column("num_envs", "num_envs"),
        t.Column("steps/s", "steps_per_s", t.rate),
        t.Column("vs smallest", "ratio_vs_smallest", t.ratio),
        t.Column("steps per CPU-second", "steps_per_cpu_s", t.rate),
        t.Column("peak memory", "memory.peak_bytes", t.nbytes),
        t.Column("compile (s)", "compile_s", t.seconds),
    ]
    seeds = [
        t.Column("seeds x envs", ("num_seeds", "num_envs_per_seed"), template="{} x {}"),
        t.Column("vmapped s", _vmapped_seconds, t.num(".2f")),
        t.Column("sequential s", "sequential.seconds", t.num(".2f")),
        t.Column("sequential / vmapped", "ratio_vs_sequential", t.ratio),
        t.Column("incl. compile: vmapped / sequential (s)", _with_compile, t.seconds),
        t.Column(
            "vmapped peak memory",
            lambda row: t.pluck(row, f"{_program(row)}.memory.peak_bytes"),
            t.nbytes,
        ),
    ]
    return [
        t.Heading(f"3. Scaling ({data['env']}, our networks, clip)"),
        t.Table(num_envs, data["num_envs"]),
        "Seeds (whole `train` runs; vmapped: one program over all seeds; sequential: the "
        "one-seed program run once per seed):",
        t.Table(seeds, data["seeds"]),
    ]


SECTION = Section("scaling", measure, report, targets)
