"""Running the stages: each entry's grid as one program, split point by point when it
diverges, with a line per run and the stage's ETA."""

from __future__ import annotations

import dataclasses
import glob
import os
import time

import numpy as np

from cimppo_jax import analysis
from cimppo_jax.sweep.run import Run
from experiments.fair import keep
from experiments.fair.plan import Plan, entry_run
from experiments.fair.rows import (
    BATCHES_FILE,
    DIVERGED_FILE,
    SPLIT_FILE,
    batch_dir,
    batches_of,
    diverged_points,
    is_split,
    point_dir,
    run_complete,
    seed_batches,
)


def _train(run: Run, run_dir) -> None:
    # One program: every point of the run's grid x seed a row, resumed from its checkpoint.
    run.train(run_dir, resume=True)


def _record_divergence(run_dir, field, value, error) -> dict:
    # ``update``: the first non-finite one (NonFiniteError.update); ``updates_done``: the
    # last one logged, where its rows (and its last checkpoint) stop.
    done = [int(r["update"]) for r in analysis.read_rows(run_dir)]
    record = {
        "field": field,
        "value": value,
        "update": getattr(error, "update", None),
        "updates_done": max(done, default=0),
        "message": str(error),
    }
    os.makedirs(run_dir, exist_ok=True)
    analysis.write_json(os.path.join(run_dir, DIVERGED_FILE), record)
    return record


def _run_entry(run: Run, run_dir):
    """Trains every point of ``run``'s one-axis grid x its seeds into ``run_dir``.

    One program on either backend (``grid={field: values}``): rows point-major, a column
    per swept field. A non-finite loss or parameter in any row stops that program
    (``NonFiniteError``); the run is then split (:data:`SPLIT_FILE`): every point runs on
    its own in :func:`point_dir`, resumable, and a point that diverges alone is recorded
    there as diverged (:data:`DIVERGED_FILE`, with the update it stopped at) while the
    others complete. A one-point run that diverges is recorded as diverged where it is.
    A finished or diverged point is not rerun.
    """
    ((field, values),) = run.grid.items()
    seeds, num_updates = list(run.seeds), run.config.num_updates
    batches = batches_of(run_dir)
    if batches is not None:  # each batch of seeds a run of its own (--seed-batch)
        for batch in batches:
            d = batch_dir(run_dir, batch)
            if not run_complete(d, field, values, batch, num_updates):
                os.makedirs(d, exist_ok=True)
                _run_entry(dataclasses.replace(run, seeds=batch), d)
        return
    if not is_split(run_dir):
        if os.path.exists(os.path.join(run_dir, DIVERGED_FILE)):
            return
        try:
            _train(run, run_dir)
            return
        except FloatingPointError as e:  # NonFiniteError: one row stops the whole program
            if len(values) == 1:
                r = _record_divergence(run_dir, field, values[0], e)
                print(f"{field}={values[0]:g} diverged at update {r['update']}: {e}", flush=True)
                return
            analysis.write_json(
                os.path.join(run_dir, SPLIT_FILE),
                {"field": field, "values": list(values), "reason": str(e)},
            )
            print(f"{e}\n-> rerunning the {len(values)} points one at a time", flush=True)
    for value in values:
        d = point_dir(run_dir, field, value)
        if os.path.exists(os.path.join(d, DIVERGED_FILE)) or run_complete(
            d, field, [value], seeds, num_updates
        ):
            continue
        os.makedirs(d, exist_ok=True)
        try:
            _train(dataclasses.replace(run, grid={field: [value]}), d)
        except FloatingPointError as e:
            r = _record_divergence(d, field, value, e)
            print(f"{field}={value:g} diverged at update {r['update']}: {e}", flush=True)


def stalls(run_dir) -> list[str]:
    """The stall reports of a run's directory and its point directories, oldest first: the
    watchdog wrote one each time it stopped a run there (``stall-<time>.txt``)."""
    found = glob.glob(os.path.join(run_dir, "**", "stall-*.txt"), recursive=True)
    return sorted(found, key=os.path.basename)


def _batch(run_dir, seeds, size) -> None:
    # Seeds in batches, each run (and committable) on its own; a run directory that already
    # holds rows of one program keeps its layout, so a resumed stage never mixes the two.
    if batches_of(run_dir) is not None or os.listdir(run_dir):
        return
    analysis.write_json(os.path.join(run_dir, BATCHES_FILE), {"batches": seed_batches(seeds, size)})


def _eta(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "unknown"
    return f"{seconds / 60:.1f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def _batch_major(plan: Plan, stage: str, jobs) -> list:
    # With --seed-batch, every entry's first batch runs before any entry's second: a stage
    # cut short (a session ends) leaves every entry with the same seeds finished.
    if not plan.seed_batch or stage == "grid":
        return jobs
    split = []
    for label, entry, values, seeds, run_dir in jobs:
        os.makedirs(run_dir, exist_ok=True)
        _batch(run_dir, seeds, plan.seed_batch)
        batches = batches_of(run_dir)
        if batches is None:  # rows of one program already there: it keeps its layout
            split.append((0, (label, entry, values, seeds, run_dir)))
            continue
        for i, b in enumerate(batches):
            job = (f"{label} seeds={b[0]}-{b[-1]}", entry, values, b, batch_dir(run_dir, b))
            split.append((i, job))
    return [job for _, job in sorted(split, key=lambda x: x[0])]


def _keep(plan: Plan, run_dir: str, tag: str) -> None:
    # A finished run's rows to --keep-rows (experiments/fair/keep.py).
    if plan.keep_rows:
        copied = keep.keep(plan.out, run_dir, plan.keep_rows)
        if copied:
            print(f"{tag}: {copied} file(s) kept in {plan.keep_rows}", flush=True)


def run_stage(plan: Plan, stage: str, jobs, progress: bool) -> dict:
    """Runs ``jobs`` (``[(label, entry, values, seeds, run_dir)]``), one stage-level line per
    run started and finished (env-steps/s, the stage's ETA). Returns ``{label: rate}``.
    With ``plan.seed_batch`` the fresh and transfer jobs run batch by batch, each batch of
    every entry before the next batch of any."""
    if plan.run_order:  # --entries's order (a stable sort: sources stay in theirs)
        jobs = sorted(jobs, key=lambda j: plan.run_order.index(j[1].name))
    jobs = _batch_major(plan, stage, jobs)
    # Steps still to run: a point finished earlier (or reused, --reuse-grid) costs nothing,
    # so the rates and the ETA count only what runs here.
    total = [
        sum(not run_complete(d, e.field, [x], s, e.config.num_updates) for x in v)
        * len(s)
        * e.config.num_updates
        * e.config.steps_per_update
        for _, e, v, s, d in jobs
    ]
    done_steps, busy, rates = 0, 0.0, {}
    for n, ((label, entry, values, seeds, run_dir), steps) in enumerate(
        zip(jobs, total, strict=True), start=1
    ):
        tag = f"[{stage} {n}/{len(jobs)}] {label}"
        num_updates = entry.config.num_updates
        if run_complete(run_dir, entry.field, values, seeds, num_updates):
            print(f"{tag}: finished earlier, skipped ({run_dir})", flush=True)
            _keep(plan, run_dir, tag)
            continue
        print(
            f"{tag}: {entry.field} {list(values)} x seeds {seeds}, "
            f"{num_updates * entry.config.steps_per_update:,} steps each -> {run_dir}",
            flush=True,
        )
        stalled = stalls(run_dir)
        if stalled:  # the watchdog ended an earlier try (exit 75): this one resumes it
            print(
                f"{tag}: stalled before ({len(stalled)}x, the last: {stalled[-1]}); "
                "resuming from its last checkpoint",
                flush=True,
            )
        os.makedirs(run_dir, exist_ok=True)
        t0 = time.perf_counter()
        _run_entry(entry_run(plan, entry, values, seeds, progress), run_dir)
        dt = time.perf_counter() - t0
        if run_complete(run_dir, entry.field, values, seeds, num_updates):
            _keep(plan, run_dir, tag)
        done_steps, busy = done_steps + steps, busy + dt
        rates[label] = steps / dt
        left = sum(total[n:]) / (done_steps / busy) if busy > 0 else float("nan")
        diverged = diverged_points(run_dir, entry.field, values)
        note = (
            "; diverged: " + ", ".join(f"{entry.field}={values[i]:g}" for i in sorted(diverged))
            if diverged
            else ""
        )
        if stalled:
            note += f"; resumed after {len(stalled)} stall(s)"
        print(
            f"{tag}: done in {dt:.0f} s, {steps / dt:,.0f} env-steps/s "
            f"(compile included){note}; stage ETA {_eta(left)}",
            flush=True,
        )
    return rates
