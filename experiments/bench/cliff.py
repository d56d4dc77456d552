"""Section ``cliff``: Brax physics steps/s against the rows of one vmapped physics call.

For each Brax preset env on its physics backend, ``rows`` training envs (the trainer's
wrappers) are stepped with random actions, ``steps`` steps per call, as one vmapped batch
and in blocks of 128, 256, ... rows (:mod:`cimppo_jax.brax.blocking`), all interleaved. On a
CPU the rate per env falls 3-5x once a call passes a size (docs/BENCHMARKS.md, "The
batch-size cliff"); the section picks the largest block within :data:`NEAR_BEST` of the
fastest (the whole batch when there is no cliff) and reports it beside the trainer's table
(:data:`cimppo_jax.brax.blocking.ENV_BLOCKS`).
"""

from __future__ import annotations

from cimppo_jax.brax.blocking import default_env_block
from experiments.bench import table as t
from experiments.bench.backends import EnvSteps
from experiments.bench.section import Context, Section
from experiments.bench.settings import Sizes
from experiments.bench.stats import median, pair_ratios
from experiments.bench.timing import interleaved, log, summary

#: A block is "before the cliff" when its steps/s is at least this share of the best block's.
NEAR_BEST = 0.9


def pick_block(rates: dict[int, float]) -> int:
    """The largest block within :data:`NEAR_BEST` of the fastest (``rows`` itself when one
    unblocked call keeps up: no cliff up to the size measured)."""
    best = max(rates.values())
    return max(b for b, r in rates.items() if r >= NEAR_BEST * best)


def agrees(table: int, chosen: int, rows: int) -> bool:
    """Whether the trainer's block (0: unblocked) is the measured pick. When nothing up to
    ``rows`` has a cliff, any table value of at least ``rows`` (or 0) agrees."""
    if chosen >= rows:
        return table == 0 or table >= rows
    return table == chosen


def _one(env: str, backend: str, rows: int, steps: int, blocks, repeats: int) -> dict:
    sizes = [b for b in blocks if b < rows] + [rows]  # rows: one unblocked call
    progs = {}
    for b in sizes:
        progs[b] = EnvSteps(env, backend, rows, steps, env_block=0 if b == rows else b)
        log(f"  {env}/{backend} block {b}: compile {progs[b].compile_s:.1f} s")
    sps = interleaved({b: p.run for b, p in progs.items()}, repeats)
    runs = {}
    for b, p in progs.items():
        runs[b] = summary(sps[b], p)
        runs[b]["ratio_vs_unblocked"] = median(pair_ratios(sps[b], sps[rows]))
    chosen = pick_block({b: r["steps_per_s"] for b, r in runs.items()})
    table = default_env_block(env, backend)
    log(
        f"  {env}/{backend}: "
        + ", ".join(f"{b}: {r['steps_per_s']:.0f}" for b, r in runs.items())
        + f" steps/s; pick {chosen}, table {table}"
    )
    return {
        "env": env,
        "backend": backend,
        "rows": rows,
        "steps_per_call": steps,
        "runs": {str(b): r for b, r in runs.items()},
        "chosen": chosen,
        "table": table,
    }


def measure(sizes: Sizes, ctx: Context | None = None) -> dict:
    out = {}
    for env, backend, rows, steps in sizes.cliff_envs:
        log(f"cliff {env}/{backend}: {rows} rows, blocks {sizes.cliff_blocks}")
        out[f"{env}/{backend}"] = _one(
            env, backend, rows, steps, sizes.cliff_blocks, sizes.cliff_repeats
        )
    return out


def targets(data: dict) -> list[dict]:
    return [
        {
            "target": f"the trainer's block is the measured pick ({label}: table "
            f"{r['table']}, pick {r['chosen']} of {r['rows']} rows)",
            "value": None,
            "met": agrees(r["table"], r["chosen"], r["rows"]),
        }
        for label, r in data.items()
    ]


def _rates(row) -> str:
    runs = row["runs"]
    return ", ".join(
        f"{'all ' + b if int(b) == row['rows'] else b}: {t.rate(r['steps_per_s'])} "
        f"({t.ratio(r['ratio_vs_unblocked'])})"
        for b, r in runs.items()
    )


def report(data: dict, results: dict) -> list:
    columns = [
        t.Column("env / backend", "label"),
        t.Column("rows x steps", ("rows", "steps_per_call"), template="{} x {}"),
        t.Column("rows per physics call: steps/s (vs unblocked)", _rates),
        t.Column("measured pick", "chosen"),
        t.Column("trainer's table", "table"),
    ]
    return [
        t.Heading("0. The batch-size cliff (Brax physics, random actions)"),
        "The same batch of training envs stepped as one vmapped call ('all') and in blocks "
        "of fewer rows; pick: the largest block within 10% of the fastest (all rows: no "
        "cliff up to the size measured); "
        "table: `cimppo_jax.brax.blocking.ENV_BLOCKS`, what the trainer uses.",
        t.Table(columns, t.labelled(data)),
    ]


SECTION = Section("cliff", measure, report, targets, shares_programs=False)
