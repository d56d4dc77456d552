"""The command line: ``python -m experiments.fair_comparison`` (or ``experiments.fair``)."""

from __future__ import annotations

import argparse
import os
import sys

from cimppo_jax import compat
from cimppo_jax.brax.trainer import PHYSICS_BACKENDS
from cimppo_jax.runs.watchdog import (
    DEFAULT_STALL_FACTOR,
    DEFAULT_STALL_TIMEOUT,
    STALL_EXIT_CODE,
    stall_timeout_type,
)
from cimppo_jax.trainers import TRAINERS
from experiments.fair import keep
from experiments.fair.plan import (
    DEFAULT_STEPS,
    ENTRIES,
    NOT_COMPARED,
    STAGES,
    TRANSFER_POINTS,
    Plan,
    make_plan,
    prepare_out,
)
from experiments.fair.report import regenerate, write_report
from experiments.fair.reuse import check_reuse, parse_reuse, reuse_grid
from experiments.fair.score import transfer_picks, write_picks, write_transfer_picks
from experiments.fair.stages import run_stage
from experiments.xla_cache import enable_compilation_cache


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        allow_abbrev=False,
        prog="python -m experiments.fair_comparison",
        description="Clip-, KL- and CIM-PPO with the same tuning budget: a grid of each "
        "entry's own coefficient, the best point on fresh seeds, the report.",
    )
    p.add_argument("--task", default=None, help="a Brax env or a Gymnasium task (one)")
    p.add_argument(
        "--backend",
        default="auto",
        choices=["auto", *TRAINERS],
        help="the trainer, as the sweep's --backend (envpool: the Gymnasium task fused)",
    )
    p.add_argument(
        "--brax-backend",
        default=None,
        choices=list(PHYSICS_BACKENDS),
        help="Brax physics backend (default: the preset's; the inverted_pendulum runs in "
        "docs/RESULTS.md used generalized)",
    )
    p.add_argument(
        "--total-steps",
        type=int,
        default=None,
        help="env steps per run (default: "
        + ", ".join(f"{k} {v:,}" for k, v in DEFAULT_STEPS.items())
        + "; else the preset's)",
    )
    p.add_argument("--grid-seeds", default="0,1,2", help="seeds of the grid stage")
    p.add_argument("--fresh-seeds", default="100..104", help="seeds of the fresh stage")
    p.add_argument(
        "--entries",
        default=",".join(ENTRIES),
        help=f"comma-separated, from {list(ENTRIES)}; they run in this order (the "
        "comparison, its config.json and its report are the same in any order)",
    )
    p.add_argument(
        "--grid",
        action="append",
        default=None,
        metavar="ENTRY=V1,V2,...",
        help="the points ENTRY's grid runs instead of its own (repeatable); every entry "
        "must keep the same number of points",
    )
    p.add_argument(
        "--reuse-grid",
        action="append",
        default=None,
        metavar="ENTRY=DIR",
        help="take ENTRY's grid points that the comparison in DIR finished (same task, "
        "seeds and config) instead of running them again (repeatable)",
    )
    p.add_argument(
        "--seed-batch",
        type=int,
        default=None,
        metavar="N",
        help="run the fresh and transfer stages' seeds N at a time, each batch a run of its "
        "own (seeds=<first>-<last>/) that can be committed when it finishes",
    )
    p.add_argument("--out", default=None, help="output directory (default: runs/fair-<task>)")
    p.add_argument(
        "--keep-rows",
        default=None,
        metavar="DIR",
        help="copy each finished run's rows (and config.json, the picks) into DIR/rows/... "
        "as it finishes, to be committed; an empty --out is first restored from DIR, so the "
        "same command continues a comparison on a fresh clone (nothing is overwritten)",
    )
    p.add_argument(
        "--stage", default="all", choices=list(STAGES), help="what to run (then the report)"
    )
    p.add_argument(
        "--transfer-from",
        default=None,
        metavar="DIR[,DIR]",
        help="comparisons on other tasks: run their 3 best points of each entry here",
    )
    p.add_argument(
        "--transfer-points",
        type=int,
        default=TRANSFER_POINTS,
        help="how many of each entry's best source points a transfer runs (at most the "
        f"source's points that did not diverge; default {TRANSFER_POINTS})",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="require --out to hold this comparison already (it is continued either way)",
    )
    p.add_argument(
        "--report-only", action="store_true", help="rebuild the report of --out; run nothing"
    )
    p.add_argument(
        "--regenerate",
        action="store_true",
        help="decide --out's report.json again with the current statistics and rewrite its "
        "report.json and report.md (no runs needed: the committed reports in docs/results)",
    )
    g = p.add_argument_group("sizes (default: the preset's; the same for every entry)")
    g.add_argument("--num-envs", type=int, default=None)
    g.add_argument("--unroll-length", type=int, default=None)
    g.add_argument("--num-minibatches", type=int, default=None)
    g.add_argument("--num-eval-envs", type=int, default=16, help="Brax: evaluation episodes")
    g.add_argument("--eval-episodes", type=int, default=10, help="Gymnasium: evaluation episodes")
    p.add_argument("--no-progress", action="store_true", help="no per-run progress bars")
    g = p.add_argument_group("the stall watchdog (cimppo_jax.runs.watchdog)")
    g.add_argument(
        "--stall-timeout",
        type=stall_timeout_type,
        default=DEFAULT_STALL_TIMEOUT,
        metavar="SECONDS|off",
        help="as the sweep's: a run that makes no progress stops the comparison with its "
        f"stacks in <run dir>/stall-<time>.txt and exit status {STALL_EXIT_CODE}; the same "
        "command resumes it (default %(default)g s; off: no watchdog)",
    )
    g.add_argument(
        "--stall-factor",
        type=float,
        default=DEFAULT_STALL_FACTOR,
        metavar="K",
        help="a chunk may take K times its expected time (default %(default)g)",
    )
    return p


def run(
    plan: Plan, stage: str, transfer_from, progress: bool, transfer_points: int = TRANSFER_POINTS
) -> None:
    """The stages of ``stage`` in order; the picks are written before a later stage runs."""
    transfer = None
    if transfer_from:
        transfer = transfer_picks(plan, transfer_from, transfer_points)
    if stage in ("grid", "all"):
        for name, source in plan.record.get("reused_grid", {}).items():
            done = reuse_grid(plan, name, source)
            if done:
                print(f"[grid] {name}: points {done} reused from {source}", flush=True)
        jobs = [
            (e.name, e, e.values, plan.grid_seeds, os.path.join(plan.out, "grid", e.name))
            for e in plan.entries
        ]
        run_stage(plan, "grid", jobs, progress)
        write_picks(plan)
    if stage in ("fresh", "all"):
        picks = write_picks(plan)
        jobs = [
            (
                e.name,
                e,
                (picks["entries"][e.name]["best"],),
                plan.fresh_seeds,
                os.path.join(plan.out, "fresh", e.name),
            )
            for e in plan.entries
        ]
        run_stage(plan, "fresh", jobs, progress)
    if transfer and stage in ("transfer", "all"):
        write_transfer_picks(plan, transfer)
        jobs = [
            (
                f"{source}/{n}",
                plan.entry(n),
                tuple(values),
                plan.fresh_seeds,
                os.path.join(plan.out, "transfer", source, n),
            )
            for source, t in transfer.items()
            for n, values in t["entries"].items()
        ]
        run_stage(plan, "transfer", jobs, progress)


def main(argv=None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    if args.report_only or args.regenerate:
        flag = "--regenerate" if args.regenerate else "--report-only"
        if args.out is None:
            parser.error(f"{flag} needs --out (a comparison's directory)")
        try:
            report = regenerate(args.out) if args.regenerate else write_report(args.out)
        except (ValueError, OSError, KeyError) as e:
            parser.error(f"{flag} {args.out!r}: {e}")
        print(report["verdict"])
        print(f"report in {args.out}/ (report.md, report.json, plots/)")
        return 0
    sources = [d for d in (args.transfer_from or "").split(",") if d]
    try:
        if args.stage == "transfer" and not sources:
            raise ValueError("--stage transfer needs --transfer-from DIR[,DIR]")
        if args.transfer_points < 1:
            raise ValueError(f"--transfer-points must be >= 1, got {args.transfer_points}")
        plan = make_plan(args)
        reuse = parse_reuse(args.reuse_grid, plan.record["entries"])
        for name, source in reuse.items():
            check_reuse(plan.record, name, source)
        if reuse:
            plan.record["reused_grid"] = reuse
        if sources:
            # readable and valid before anything is written
            transfer_picks(plan, sources, args.transfer_points)
        if plan.keep_rows:
            keep.check_records(plan.keep_rows, plan.record, NOT_COMPARED)
            keep.check_records(plan.out, plan.record, NOT_COMPARED, "--out")  # before a copy
            has_record = os.path.exists(os.path.join(plan.out, "config.json"))
            if not has_record and os.path.isdir(plan.out) and os.listdir(plan.out):
                raise ValueError(
                    f"--out {plan.out!r} is not empty and holds no config.json; "
                    "choose another --out"
                )
            restored = keep.restore(plan.keep_rows, plan.out)
            if restored:
                print(f"restored {restored} file(s) from {plan.keep_rows}", flush=True)
        prepare_out(plan, args.resume, argv)
    except (ValueError, OSError, compat.IncompatibleVersionsError) as e:
        parser.error(str(e))
    enable_compilation_cache()  # the next batch or a resume reads what this one compiled
    print(
        f"fair comparison on {plan.task}: entries {plan.record['entries']}, "
        f"{len(plan.grid_seeds)} grid seeds, {len(plan.fresh_seeds)} fresh seeds -> {plan.out}",
        flush=True,
    )
    try:
        run(plan, args.stage, sources, not args.no_progress, args.transfer_points)
    except KeyboardInterrupt:
        print(f"stopped; the same command continues in {plan.out}", flush=True)
        return 130
    except ValueError as e:  # e.g. --stage fresh before the grid is finished
        write_report(plan.out)  # what is there so far (e.g. every point diverged)
        parser.error(str(e))
    report = write_report(plan.out)
    print("\n" + report["verdict"])
    print(f"\nreport in {plan.out}/ (report.md, report.json, plots/)")
    return 0
