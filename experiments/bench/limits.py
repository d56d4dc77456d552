"""Section ``limits``: rollout alone and the update alone, at the training program's sizes.

How close training gets to the rollout rate (env step + policy forward), the split of a
training step into rollout and update, and the update's matmul FLOP/s against this
machine's measured ``jnp.dot`` rate (:data:`PEAK`, measured first).
"""

from __future__ import annotations

from experiments.bench import table as t
from experiments.bench.flops import Matmul, measure_matmul_peak
from experiments.bench.programs import FusedTrain, RolloutOnly, UpdateOnly, cached
from experiments.bench.section import Context, Section
from experiments.bench.settings import Sizes
from experiments.bench.stats import compare, median, pair_ratios, target_row
from experiments.bench.timing import interleaved, log, summary

TARGET_VS_ROLLOUT = 0.9  # issue 31 (0.85 before)


def measure_peak(sizes: Sizes, ctx: Context) -> dict:
    log(f"matmul peak, sizes {sizes.matmul_sizes}")
    peak = measure_matmul_peak(sizes.matmul_sizes, sizes.repeats)
    log(f"  {t.flops(peak['flops_per_s'])}")
    return peak


def measure(sizes: Sizes, ctx: Context) -> dict:
    """Training against rollout alone and update alone, at the same sizes, interleaved.

    The machine's matmul rate (``matmul_peak``'s best size) is measured in the same
    rounds, so the update's efficiency is a pair-by-pair ratio too.
    """
    peak = ctx.results["matmul_peak"]
    out = {}
    for s in sizes.limits:
        log(f"limits {s.label}: compiling train, rollout-only, update-only")
        rollout = RolloutOnly(s)
        rollout.run()  # a real batch for the update
        progs = {
            "train": cached(ctx.cache, ("train", s, "clip"), lambda s=s: FusedTrain(s, "clip")),
            "rollout_only": rollout,
            "update_only": UpdateOnly(s, rollout.batch),
            "matmul": cached(
                ctx.cache, ("matmul", peak["best_size"]), lambda: Matmul(peak["best_size"])
            ),
        }
        sps = interleaved({k: p.run for k, p in progs.items()}, sizes.repeats)
        upd, mm, r = progs["update_only"], sps.pop("matmul"), sizes.repeats
        cpu = {k: progs[k].cpu_s[-r:] for k in sps}
        wall = {k: progs[k].wall_s[-r:] for k in sps}
        per_step = {k: [x / s.train_steps for x in v] for k, v in wall.items()}
        cpu_per_step = {k: [x / s.train_steps for x in v] for k, v in cpu.items()}
        flops_per_s = [upd.matmul_flops / x for x in per_step["update_only"]]
        efficiency = pair_ratios(flops_per_s, mm)
        cpu_efficiency = pair_ratios(
            [upd.matmul_flops / x for x in cpu_per_step["update_only"]],
            progs["matmul"].cpu_rates(r),
        )
        target = TARGET_VS_ROLLOUT if s.label in sizes.limit_targets else None
        ratio = compare(
            sps["train"],
            sps["rollout_only"],
            b_name="rollout_only",
            ratio_key="ratio_vs_limit",
            target=target,
            target_text=f"ratio_vs_limit >= {TARGET_VS_ROLLOUT:g}" if target else None,
            cpu=(progs["train"].cpu_rates(r), progs["rollout_only"].cpu_rates(r)),
        )

        def share(times):
            ro, up = times["rollout_only"], times["update_only"]
            return median([u / (a + u) for a, u in zip(ro, up, strict=True)])

        out[s.label] = {
            "setting": s.describe(),
            "runs": {k: summary(sps[k], progs[k]) for k in sps},
            "train_vs_rollout_limit": ratio,
            "time_split_per_training_step": {
                "train_s": median(per_step["train"]),
                "rollout_s": median(per_step["rollout_only"]),
                "update_s": median(per_step["update_only"]),
                "update_share": share(per_step),
                "rollout_share": 1.0 - share(per_step),
                "update_share_cpu": share(cpu_per_step),
                "unaccounted_s": median(
                    [x - a - u for x, a, u in zip(*per_step.values(), strict=True)]
                ),
                "method": "rollout and update timed alone at the same sizes, interleaved "
                "with training; share = update / (rollout + update), pair by pair; "
                "update_share_cpu from process CPU time",
            },
            "update_flops": {
                "matmul_flops_per_update": upd.matmul_flops,
                "count": "dot_general FLOPs of the update's jaxpr, scans multiplied out"
                + (f" ({upd.while_loops} while loops counted once)" if upd.while_loops else ""),
                "flops_per_s": median(flops_per_s),
                "matmul_peak_flops_per_s": median(mm),
                "matmul_size": peak["best_size"],
                "efficiency_vs_peak": median(efficiency),
                "efficiency_vs_peak_cpu": median(cpu_efficiency),
                "method": "update FLOP/s over the jnp.dot rate measured in the same rounds, "
                "pair by pair; _cpu: the same with process CPU time",
            },
        }
        log(
            f"  train {ratio['steps_per_s']:.0f}, rollout-only "
            f"{ratio['rollout_only_steps_per_s']:.0f} steps/s (x{ratio['ratio_vs_limit']:.2f}); "
            f"update share {share(per_step):.0%}, {t.flops(median(flops_per_s))} "
            f"({median(efficiency):.0%} of jnp.dot)"
        )
    return out


def targets(data: dict) -> list[dict]:
    return [
        target_row(
            f"training >= {TARGET_VS_ROLLOUT:g}x rollout-only ({label})", c, "ratio_vs_limit"
        )
        for label, r in data.items()
        if "target" in (c := r["train_vs_rollout_limit"])
    ]


def report(data: dict, results: dict) -> list:
    peak = results.get("matmul_peak", {})
    split = "time_split_per_training_step"
    columns = [
        t.Column("setting", "label"),
        t.Column("train steps/s", "train_vs_rollout_limit.steps_per_s", t.rate),
        t.Column("rollout-only steps/s", "train_vs_rollout_limit.rollout_only_steps_per_s", t.rate),
        t.with_cpu(
            "train / rollout (CPU time)",
            "train_vs_rollout_limit.ratio_vs_limit",
            "train_vs_rollout_limit.cpu_ratio",
        ),
        t.Column(
            "per step: rollout / update / train (ms)",
            tuple(f"{split}.{k}" for k in ("rollout_s", "update_s", "train_s")),
            t.num(".1f", scale=1e3),
        ),
        t.with_cpu(
            "update share (CPU time)",
            f"{split}.update_share",
            f"{split}.update_share_cpu",
            t.percent,
        ),
        t.Column("update matmul FLOP/s", "update_flops.flops_per_s", t.flops),
        t.with_cpu(
            "of jnp.dot rate (CPU time)",
            "update_flops.efficiency_vs_peak",
            "update_flops.efficiency_vs_peak_cpu",
            t.percent,
        ),
    ]
    return [
        t.Heading("2. Limits: rollout alone, update alone"),
        f"Matmul rate of this machine: {t.flops(peak.get('flops_per_s'))} "
        f"({peak.get('method', '')}); the efficiency column divides the update's matmul "
        "FLOP/s by the `jnp.dot` rate measured in the same rounds, pair by pair.",
        t.Table(columns, t.labelled(data)),
    ]


PEAK = Section("matmul_peak", measure_peak, part_of="limits")
SECTION = Section("limits", measure, report, targets)
