"""Reproduces the Gymnasium targets: ``tuned`` preset, 5 seeds, all three penalties.

Examples::

    python -m experiments.gym_targets --task pendulum          # ~10-20 min on 2 CPU cores
    python -m experiments.gym_targets --task lunar --seeds 5
    python -m experiments.gym_targets --task bipedal --total-steps 1000000   # a partial run
    python -m experiments.gym_targets --task paper             # the paper preset, 4 tasks
    python -m experiments.gym_targets --check                  # only re-read the results

Each task is one ``python -m experiments.sweep`` run in ``<root>/<task>`` (default root
``runs/gym-targets``); an interrupted task continues with ``--resume`` when run again. The
targets (mean final return over seeds, the deterministic evaluation at the end of the
run) and the SB3 zoo's PPO reference points are printed beside the results, per penalty,
and written to ``<root>/targets.json``.

``--penalty clip|kl|cim|cim_paper|cim_authors`` runs one penalty of a task in
``<root>/<task>-<penalty>``, so that they can run as processes at once (a host-stepped run
keeps about one core busy). ``cim`` is the default squared CIM, ``cim_paper`` the paper's
literal square-root CIM (the ``paper`` variant of :mod:`cimppo_jax.penalties.cim`; the
committed Fig. 5 runs used it under the name ``cim``), ``cim_authors`` the authors' code's
(``--cim-variant authors``); ``all`` runs the first three. The paper preset's Fig. 5 as
committed, with the authors' variant added::

    for p in clip kl cim_paper cim_authors; do
        python -m experiments.gym_targets --task paper --penalty $p &
    done

A run that stalls (a hang in XLA: :mod:`cimppo_jax.runs.watchdog`, ``--stall-timeout``)
ends this command with exit status 75 and every thread's stack in
``<root>/<task>/stall-<time>.txt``; the same command resumes it (and says it stalled before).

The results step (also ``--check``) merges such split runs into ``<root>/<task>-merged``
(``metrics.csv``, ``summary.json``, curves), after checking that they differ in nothing but
the penalty (and the CIM variant); the comparison there is taken at the budget all of them reached.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from cimppo_jax import analysis, tasks
from cimppo_jax.analysis.results import RETURN_RANGES
from cimppo_jax.penalties import PAPER_PENALTIES
from cimppo_jax.penalties.labels import labels
from cimppo_jax.runs.watchdog import (
    DEFAULT_STALL_FACTOR,
    DEFAULT_STALL_TIMEOUT,
    STALL_EXIT_CODE,
    check_stall_options,
    stall_reports,
    stall_timeout_type,
)

#: ``{short name: (env, target return, at steps, SB3 zoo PPO reference (return, steps))}``
TARGET_TASKS = {
    t.short: (t.name, *(t.target or (None, None)), t.reference)
    for t in tasks.TASKS.values()
    if t.short is not None  # the Gymnasium tasks (a Brax env has no short name)
}


#: The run labels a task can be split into: the paper's three and the CIM variants that are
#: the comparison's entries (:mod:`cimppo_jax.penalties.labels`), label -> ``--cim-variant``.
VARIANT_PENALTIES = {n: lb.variant for n, lb in labels().items() if lb.variant and lb.entry}
PENALTIES = (*PAPER_PENALTIES, *VARIANT_PENALTIES)


def sweep_spec(task, args):
    """``(spec, out)``: the :class:`~experiments.sweep.SweepSpec` of one task and its output."""
    from experiments.sweep import SweepSpec

    split = args.penalty != "all"
    out = os.path.join(args.root, f"{task}-{args.penalty}" if split else task)
    spec = dict(
        env=["paper" if task == "paper" else TARGET_TASKS[task][0]],
        preset="paper" if task == "paper" else "tuned",
        seeds=args.seeds,
        out=out,
        total_steps=args.total_steps or None,
        gym_vector=args.gym_vector,
        no_progress=args.no_progress,
        resume=os.path.exists(os.path.join(out, "config.json")),
        stall_timeout=getattr(args, "stall_timeout", DEFAULT_STALL_TIMEOUT),
        stall_factor=getattr(args, "stall_factor", DEFAULT_STALL_FACTOR),
    )
    if args.penalty in VARIANT_PENALTIES:
        spec.update(penalty=["cim"], cim_variant=VARIANT_PENALTIES[args.penalty])
    else:
        spec.update(penalty=[args.penalty])
    return SweepSpec(**spec), out


def merge_split(root, task) -> str | None:
    """Merges ``<root>/<task>-{clip,kl,cim,cim_authors}`` into ``<root>/<task>-merged``;
    returns it.

    ``None`` when there is no split run of ``task``. Raises ``ValueError`` when the split
    runs differ in anything but the penalty and CIM variant (their comparison would not be
    fair); see :func:`cimppo_jax.analysis.merge_runs`.
    """
    parts = [os.path.join(root, f"{task}-{p}") for p in PENALTIES]
    parts = [d for d in parts if os.path.exists(os.path.join(d, "metrics.csv"))]
    if not parts:
        return None
    out = analysis.merge_runs(
        parts,
        os.path.join(root, f"{task}-merged"),
        vary=("penalty", "cim_variant"),
        order=PENALTIES,
    )
    print(f"merged {', '.join(parts)} -> {out}")
    return out


def _number(v):
    # summary.json holds null where a number is missing (no evaluation yet, one seed).
    return float("nan") if v is None else float(v)


def check(root) -> list:
    """Rows ``{task, env, penalty, mean, ci95, final, steps, target, met, reference}``;
    ``final`` is the final return as the sweep's table shows it
    (:func:`cimppo_jax.analysis.final_return_cell`)."""
    rows = []
    sources = []
    for task in list(TARGET_TASKS) + ["paper"]:
        sources.append((task, os.path.join(root, task, "summary.json")))
        if merge_split(root, task):
            sources.append((task, os.path.join(root, f"{task}-merged", "summary.json")))
    for task, path in sources:
        if not os.path.exists(path):
            continue
        with open(path) as f:
            summary = json.load(f)
        for s in summary:
            env = s["env"]
            spec = next((v for v in TARGET_TASKS.values() if v[0] == env), None)
            target = spec[1] if spec and task != "paper" else None
            at = spec[2] if spec and task != "paper" else None
            met = None
            eval_step = s.get("final_return_step", s["steps"])
            mean = _number(s["final_return_mean"])
            if target is not None:
                met = bool(mean >= target and eval_step <= at)
            rows.append(
                {
                    "task": task,
                    "env": env,
                    "penalty": s["penalty"],
                    "kernel": s["kernel"],
                    "seeds": len(s["seeds"]),
                    "steps": s["steps"],
                    "eval_step": eval_step,
                    "mean": mean,
                    "ci95": _number(s["final_return_ci95"]),
                    "final": analysis.final_return_cell(s, RETURN_RANGES.get(env)),
                    "train_mean": _number(s["final_train_return_mean"]),
                    "target": target,
                    "target_steps": at,
                    "met": met,
                    "reference": spec[3] if spec else None,
                    "comparison": (s.get("task_comparison") or {}).get("sentence"),
                }
            )
    return rows


def print_rows(rows):
    head = (
        f"{'task':<9} {'env':<26} {'penalty':<11} {'seeds':>5} {'ran':>9} {'eval at':>9}  "
        f"{'final return':>16}  target"
    )
    print(head + "\n" + "-" * len(head))
    sentences = {}
    for r in rows:
        tgt = (
            ""
            if r["target"] is None
            else (
                f">= {r['target']:g} by {r['target_steps']:,}: {'met' if r['met'] else 'NOT met'}"
            )
        )
        print(
            f"{r['task']:<9} {r['env']:<26} {r['penalty']:<11} {r['seeds']:>5} "
            f"{r['steps']:>9} {r['eval_step']:>9}  {r['final']:>16}  {tgt}"
        )
        if r["comparison"]:
            sentences[(r["task"], r["env"])] = f"[{r['task']}] {r['comparison']}"
    for s in sentences.values():
        print(s)


def main(argv=None):
    p = argparse.ArgumentParser(
        allow_abbrev=False,
        prog="python -m experiments.gym_targets",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--task", nargs="+", default=["pendulum"], choices=list(TARGET_TASKS) + ["paper", "all"]
    )
    p.add_argument(
        "--penalty",
        default="all",
        choices=["all", *PENALTIES],
        help="run one penalty only, in <root>/<task>-<penalty> (see above)",
    )
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument(
        "--total-steps", type=int, default=None, help="override the preset's budget (a partial run)"
    )
    p.add_argument("--root", default=os.path.join("runs", "gym-targets"))
    p.add_argument("--gym-vector", default="sync", choices=["sync", "async"])
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--stall-timeout",
        type=stall_timeout_type,
        default=DEFAULT_STALL_TIMEOUT,
        metavar="SECONDS|off",
        help="the sweep's stall watchdog floor (default %(default)g s); a stall exits with "
        f"status {STALL_EXIT_CODE}, the same command resumes",
    )
    p.add_argument("--stall-factor", type=float, default=DEFAULT_STALL_FACTOR, metavar="K")
    p.add_argument("--check", action="store_true", help="only read and print the results")
    args = p.parse_args(argv)
    try:
        check_stall_options(args.stall_timeout, args.stall_factor)
    except ValueError as e:
        p.error(str(e))
    tasks = list(TARGET_TASKS) + ["paper"] if "all" in args.task else args.task
    if args.check and not os.path.isdir(args.root):
        p.error(f"--check: no results in {args.root!r} (no such directory); give --root")
    if not args.check:
        from experiments import sweep

        for task in tasks:
            spec, out = sweep_spec(task, args)
            print(f"== {task}: python -m experiments.sweep {' '.join(spec.to_argv())}")
            stalled = stall_reports(out)
            if stalled:  # the watchdog ended an earlier try (exit 75): this one resumes it
                print(
                    f"== {task}: stalled before ({len(stalled)}x, the last: {stalled[-1]}); "
                    "resuming from its last checkpoint"
                )
            code = sweep.run_sweep(spec)
            if code:
                return code
    rows = check(args.root)
    print()
    print_rows(rows)
    os.makedirs(args.root, exist_ok=True)
    analysis.write_json(os.path.join(args.root, "targets.json"), rows)
    print(f"\ntargets in {os.path.join(args.root, 'targets.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
