"""Section ``fused``: our fused trainer against Brax's PPO trainer at identical settings.

Ours (:func:`cimppo_jax.brax.trainer.make_train_step`, clip) against
``brax.training.agents.ppo.train`` (clip), then our kl and cim penalties against our clip;
all of one setting interleaved inside one Brax run (docs/BENCHMARKS.md, "Brax").
"""

from __future__ import annotations

from experiments.bench import table as t
from experiments.bench.brax_reference import brax_ppo
from experiments.bench.programs import FusedTrain, cached
from experiments.bench.section import Context, Section
from experiments.bench.settings import PENALTIES, Sizes
from experiments.bench.stats import compare, median, penalty_cost, target_row
from experiments.bench.timing import log, summary


def measure(sizes: Sizes, ctx: Context) -> dict:
    """Ours (clip, kl, cim) against Brax (clip), all interleaved in one Brax run per env."""
    out = {}
    for s in sizes.fused:
        penalties = ("clip",)
        if sizes.penalty_envs is None or s.env in sizes.penalty_envs:
            penalties += tuple(p for p in sizes.penalties if p != "clip")
        log(f"fused {s.label}: compiling ours ({', '.join(penalties)})")
        ours = {}
        for pen in penalties:
            ours[pen] = cached(
                ctx.cache, ("train", s, pen), lambda s=s, pen=pen: FusedTrain(s, pen)
            )
            log(f"  ours {pen}: compile {ours[pen].compile_s:.1f} s")
        runs = {pen: [] for pen in penalties}
        for pen in penalties:
            ours[pen].run()  # warm-up

        def between(i, ours=ours, runs=runs, penalties=penalties):
            k = i % len(penalties)
            for pen in penalties[k:] + penalties[:k]:
                runs[pen].append(ours[pen].run())

        log(f"fused {s.label}: Brax's trainer, {sizes.repeats} timed epochs, ours interleaved")
        brax = brax_ppo(s, sizes.repeats, between)
        log(
            f"  brax compile {t.seconds(brax['compile_s'])} s, {brax['steps_per_s']:.0f} "
            f"steps/s; ours {median(runs['clip']):.0f} steps/s"
        )
        cpu_sps = {p: ours[p].cpu_rates(sizes.repeats) for p in penalties}
        brax_cpu_sps = [s.steps_per_call / c for c in brax["cpu_s_repeats"]]
        comparisons = {
            "ours_vs_brax": compare(
                runs["clip"],
                brax["steps_per_s_repeats"],
                b_name="brax",
                ratio_key="ratio_vs_brax",
                target=(
                    sizes.fused_target
                    if sizes.fused_targets is None or s.label in sizes.fused_targets
                    else None
                ),
                cpu=(cpu_sps["clip"], brax_cpu_sps),
            ),
        }
        for pen in penalties[1:]:
            comparisons[f"{pen}_vs_clip"] = penalty_cost(
                runs[pen], runs["clip"], cpu=(cpu_sps[pen], cpu_sps["clip"])
            )
        out[s.label] = {
            "setting": s.describe(),
            "runs": {
                "brax_clip": brax,
                **{f"ours_{pen}": summary(runs[pen], ours[pen]) for pen in penalties},
            },
            "comparisons": comparisons,
        }
    return out


def targets(data: dict) -> list[dict]:
    rows = []
    for label, r in data.items():
        c = r["comparisons"]
        if "target" in c["ours_vs_brax"]:
            rows.append(
                target_row(
                    f"fused >= {c['ours_vs_brax']['target_value']:g}x Brax ({label})",
                    c["ours_vs_brax"],
                    "ratio_vs_brax",
                )
            )
        for key in c:
            if key.endswith("_vs_clip"):
                pen = key.removesuffix("_vs_clip")
                rows.append(
                    target_row(f"{pen} cost <= 10% over clip ({label})", c[key], "cost_over_clip")
                )
    return rows


def _penalty_table(data: dict) -> list:
    """Each penalty's cost over clip, for the settings that ran any penalty but clip."""
    pens = [
        p for p in PENALTIES[1:] if any(f"{p}_vs_clip" in r["comparisons"] for r in data.values())
    ]
    if not pens:
        return []

    def clip_rate(r):  # every penalty comparison holds the same clip runs
        have = [p for p in pens if f"{p}_vs_clip" in r["comparisons"]]
        return r["comparisons"][f"{have[0]}_vs_clip"]["clip_steps_per_s"]

    columns = [t.Column("setting", "label"), t.Column("clip steps/s", clip_rate, t.rate)]
    for pen in pens:
        columns += [
            t.Column(f"{pen} steps/s", f"comparisons.{pen}_vs_clip.steps_per_s", t.rate),
            t.Column(f"{pen} cost", f"comparisons.{pen}_vs_clip.cost_over_clip", t.num("+.1%")),
        ]
    names = ["clip", *pens]
    columns.append(
        t.Column(
            f"compile {' / '.join(names)} (s)",
            tuple(f"runs.ours_{q}.compile_s" for q in names),
            t.seconds,
        )
    )
    rows = [r for r in t.labelled(data) if any(f"{p}_vs_clip" in r["comparisons"] for p in pens)]
    return [
        "Penalty cost over clip (our trainer; cost = median of pair-by-pair clip / penalty "
        "steps/s ratios, minus 1; target <= 10%):",
        t.Table(columns, rows),
    ]


def report(data: dict, results: dict) -> list:
    columns = [
        t.Column("setting", "label"),
        t.Column("ours steps/s", "comparisons.ours_vs_brax.steps_per_s", t.rate),
        t.Column("Brax steps/s", "comparisons.ours_vs_brax.brax_steps_per_s", t.rate),
        t.Column("ours / Brax", "comparisons.ours_vs_brax.ratio_vs_brax", t.ratio),
        t.Column("ours / Brax (CPU time)", "comparisons.ours_vs_brax.cpu_ratio", t.ratio),
        t.Column(
            "compile ours / Brax (s)",
            ("runs.ours_clip.compile_s", "runs.brax_clip.compile_s"),
            t.seconds,
        ),
        t.Column(
            "peak memory ours / Brax",
            ("runs.ours_clip.memory.peak_bytes", "runs.brax_clip.memory.peak_bytes"),
            t.nbytes,
        ),
    ]
    return [
        t.Heading("1. Fused trainer vs Brax's PPO trainer (clip penalty, identical settings)"),
        t.Table(columns, t.labelled(data)),
        *_penalty_table(data),
    ]


SECTION = Section("fused", measure, report, targets)
