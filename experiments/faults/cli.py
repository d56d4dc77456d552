"""The campaign (a reference run, then seeded trials of every fault kind), its table, and
the command line."""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import sys
import time

from experiments.faults.harness import EXACT_RESUME, KINDS, RUNNERS, read_logs, set_cache, train
from experiments.faults.inject import run_trial


def schedule(trials: int, rng, kinds=KINDS) -> list:
    """``trials`` fault kinds: every kind in turn, each round in a random order."""
    out = []
    while len(out) < trials:
        kinds = list(kinds)
        rng.shuffle(kinds)
        out.extend(kinds)
    return out[:trials]


def campaign(
    runner, trials, out_dir, cache_dir, seed, kinds=None, log=print, on_trial=None, among=KINDS
) -> list:
    """The reference run and ``trials`` faults of ``runner`` under ``out_dir/runner``
    (``kinds``: the fault kinds in order, instead of a seeded schedule of ``trials``);
    ``on_trial(records)`` after each trial; ``among``: the kinds the schedule draws."""
    rng = random.Random(f"{seed}-{runner}")
    base = os.path.join(out_dir, runner)
    ref_dir = os.path.join(base, "reference")
    shutil.rmtree(ref_dir, ignore_errors=True)
    t0 = time.monotonic()
    train(runner, ref_dir)
    reference = read_logs(ref_dir)
    log(f"{runner}: reference run in {time.monotonic() - t0:.1f} s")
    records = []
    for i, kind in enumerate(kinds or schedule(trials, rng, among)):
        trial_dir = os.path.join(base, f"trial{i:03d}-{kind.replace('@', '-')}")
        shutil.rmtree(trial_dir, ignore_errors=True)
        record = run_trial(runner, kind, trial_dir, cache_dir, reference, rng)
        record["trial"] = i
        records.append(record)
        log(
            f"{runner} #{i} {kind}: {'recovered' if record['recovered'] else 'NOT RECOVERED'} "
            f"({record['seconds']} s) {json.dumps(record['fault'])}"
        )
        if record["recovered"]:
            shutil.rmtree(trial_dir, ignore_errors=True)  # keep only what failed
        if on_trial is not None:
            on_trial(records)
    return records


def table(records) -> list:
    """One row per runner and fault kind (and a total per runner). ``missed``: signals
    that found the run already finished or did not stop it (not counted as injected);
    the row counts cover every trial."""
    out = []
    for runner in RUNNERS:
        mine = [r for r in records if r["runner"] == runner]
        for kind in [*KINDS, "all"]:
            rs = [r for r in mine if kind in ("all", r["kind"])]
            if not rs:
                continue
            out.append(
                dict(
                    runner=runner,
                    kind=kind,
                    injected=sum(r["injected"] for r in rs),
                    recovered=sum(r["recovered"] and r["injected"] for r in rs),
                    missed=sum(not r["injected"] for r in rs),
                    rows_lost=sum(r["rows_lost"] for r in rs),
                    rows_duplicated=sum(r["rows_duplicated"] for r in rs),
                    rows_glued=sum(r["rows_glued"] for r in rs),
                    during_save=sum(r["fault"].get("during_save", False) for r in rs),
                    stalls_caught=sum(bool(r["fault"].get("detected")) for r in rs),
                    fallbacks=sum(bool(r["resume"].get("fallback_warnings")) for r in rs),
                    exact=sum(r["exact"] is True for r in rs) if EXACT_RESUME[runner] else None,
                )
            )
    return out


def format_table(rows) -> str:
    cols = [
        "runner",
        "kind",
        "injected",
        "recovered",
        "missed",
        "rows_lost",
        "rows_duplicated",
        "rows_glued",
        "during_save",
        "stalls_caught",
        "fallbacks",
        "exact",
    ]
    cells = [cols] + [["-" if r[c] is None else str(r[c]) for c in cols] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(cols))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        allow_abbrev=False,
        prog="python -m experiments.faults",
        description="Inject stops, torn logs and damaged checkpoints; resume; check.",
    )
    p.add_argument("--trials", type=int, default=10, help="faults per runner (default 10)")
    p.add_argument("--runner", choices=[*RUNNERS, "both"], default="both")
    p.add_argument(
        "--kinds", nargs="+", choices=KINDS, default=list(KINDS), help="fault kinds (default: all)"
    )
    p.add_argument("--out", default=os.path.join("runs", "faults"), help="output directory")
    p.add_argument("--seed", type=int, default=None, help="RNG seed (default: drawn, printed)")
    p.add_argument("--cache-dir", default=None, help="compilation cache (default: OUT/jax-cache)")
    p.add_argument("--child", choices=RUNNERS, default=None, help=argparse.SUPPRESS)
    p.add_argument("--child-stall-timeout", type=float, default=None, help=argparse.SUPPRESS)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error(f"--trials must be a positive int, got {args.trials}")
    cache_dir = args.cache_dir or os.path.join(args.out, "jax-cache")
    set_cache(cache_dir)
    if args.child:  # one run, to be stopped by the parent
        train(args.child, args.out, stall_timeout=args.child_stall_timeout)
        return 0
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**31)
    runners = RUNNERS if args.runner == "both" else (args.runner,)
    command = "python -m experiments.faults " + " ".join(
        sys.argv[1:] if argv is None else list(argv)
    )
    print(f"faults: seed {seed} (--seed {seed} repeats this campaign)", flush=True)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.monotonic()
    done: list = []
    path = os.path.join(args.out, "faults.json")

    def write(current, finished=False):  # after every trial: a cut-short campaign still counts
        result = dict(
            command=command,
            seed=seed,
            trials_per_runner=args.trials,
            finished=finished,
            seconds=round(time.monotonic() - t0, 1),
            table=table(done + current),
            trials=done + current,
        )
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(result, f, indent=1)
        os.replace(tmp, path)

    for runner in runners:
        done += campaign(
            runner,
            args.trials,
            args.out,
            cache_dir,
            seed,
            log=lambda s: print(s, flush=True),
            on_trial=write,
            among=tuple(args.kinds),
        )
    write([], finished=True)
    records = done
    print("\n" + format_table(table(records)))
    print(f"\n{path}")
    return 0 if all(r["recovered"] for r in records if r["injected"]) else 1
