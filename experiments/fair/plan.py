"""The comparison's plan: its entries and grids, their configs (the sweep's presets), and
``--out``'s ``config.json``."""

from __future__ import annotations

import dataclasses
import datetime
import json
import os

import numpy as np

from cimppo_jax import analysis, compat, tasks
from cimppo_jax.penalties.cim import ALPHA_GRID as CIM_ALPHA_GRID
from cimppo_jax.penalties.labels import labels
from cimppo_jax.ppo.grid import grid_points, stack_hparams
from cimppo_jax.runs.configio import dict_diff
from cimppo_jax.runs.loop import RunOptions
from cimppo_jax.runs.watchdog import (
    DEFAULT_STALL_FACTOR,
    DEFAULT_STALL_TIMEOUT,
    check_stall_options,
)
from cimppo_jax.sweep.run import Run
from cimppo_jax.trainers import get_trainer
from experiments import sweep
from experiments.fair.record import make_record, normalise


def _entries() -> dict:
    # The comparison's entries are the run labels marked as entries (every penalty with a
    # ``tuning``, CIM's by its paper and authors forms), each tuned as its penalty is.
    out = {}
    for name, label in labels().items():
        if label.entry and label.tuning is not None:  # an untuned penalty has no grid
            field, values = label.tuning
            out[name] = (label.penalty, label.variant, field, tuple(values))
    return out


#: ``entry -> (penalty, cim variant or None, swept field)``, from the run labels' table.
ENTRIES = {n: e[:3] for n, e in _entries().items()}
#: Each entry's points of its own coefficient (``Penalty.tuning``): the same count for all.
GRIDS = {n: e[3] for n, e in _entries().items()}
#: The CIM weight: 5 points, geometric from 0.01 to 30 (2 significant digits).
ALPHA_GRID = CIM_ALPHA_GRID
#: Env steps per run where the protocol sets them (the task table); others: the preset's.
DEFAULT_STEPS = tasks.column("comparison_steps")
STAGES = ("grid", "fresh", "transfer", "all")
DEFAULT_GRID_SEEDS = (0, 1, 2)
DEFAULT_FRESH_SEEDS = (100, 101, 102, 103, 104)
#: Deterministic evaluations per run (about; the last update is always evaluated).
EVALS_PER_RUN = 10
#: Grid points of each entry a transfer runs by default (the source's best first).
TRANSFER_POINTS = 3
#: Settings of ``config.json`` that do not change what runs.
NOT_COMPARED = ("command", "versions", "created")


def parse_grids(items, names) -> dict:
    """``--grid ENTRY=V1,V2,...`` (repeatable) as ``{entry: values}``: the points an entry
    runs instead of its table grid. Every entry run must then have the same number of points
    (the equal tuning budget); ValueError otherwise."""
    out = {}
    for item in items or ():
        name, sep, text = item.partition("=")
        if not sep or name not in names:
            raise ValueError(
                f"invalid --grid {item!r}; give ENTRY=V1,V2,... with ENTRY one of {names}"
            )
        if name in out:
            raise ValueError(f"invalid --grid {item!r}: {name} is given twice")
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise ValueError(f"invalid --grid {item!r}: the values must be numbers") from None
        if len(set(values)) != len(values) or not all(np.isfinite(values)):
            raise ValueError(f"invalid --grid {item!r}: need distinct finite values")
        out[name] = values
    sizes = {n: len(out.get(n, GRIDS[n])) for n in names}
    if len(set(sizes.values())) > 1:
        raise ValueError(
            f"invalid --grid: every entry needs the same number of points (the equal tuning "
            f"budget), got {sizes}"
        )
    return out


def parse_seeds(text: str, flag: str) -> list[int]:
    """``"0,1,2"`` or ``"100..104"`` (inclusive) as distinct ints; ValueError otherwise."""
    try:
        if ".." in text:
            lo, hi = (int(p) for p in text.split(".."))
            seeds = list(range(lo, hi + 1))
        else:
            seeds = [int(p) for p in text.split(",")]
    except ValueError:
        raise ValueError(
            f"invalid {flag} {text!r}; give comma-separated ints (0,1,2) or a range (100..104)"
        ) from None
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ValueError(f"invalid {flag} {text!r}: need distinct seeds >= 0, at least one")
    return seeds


@dataclasses.dataclass(frozen=True)
class Entry:
    """One entry of the comparison: its grid-stage :class:`~cimppo_jax.sweep.run.Run` (its
    grid the entry's one swept field, its seeds the grid seeds), which the fresh and
    transfer stages run again on other points and seeds (:func:`entry_run`)."""

    run: Run

    @property
    def name(self) -> str:
        return self.run.penalty

    @property
    def field(self) -> str:
        (field,) = self.run.grid
        return field

    @property
    def values(self) -> tuple:
        return self.run.grid[self.field]

    @property
    def kernel(self) -> str:
        return self.run.kernel

    @property
    def config(self):  # TrainConfig or GymTrainConfig, the preset's coefficient
        return self.run.config

    @property
    def ids(self) -> dict:
        return self.run.ids


@dataclasses.dataclass
class Plan:
    task: str
    kind: str  # the trainer: "brax", "gym" or "envpool"
    entries: list
    grid_seeds: list
    fresh_seeds: list
    out: str
    record: dict  # what config.json holds
    #: The order the entries run in (``--entries``'s); not part of the comparison.
    run_order: list = dataclasses.field(default_factory=list)
    #: The stall watchdog's floor (``None``: off) and factor; not part of the comparison.
    stall_timeout: float | None = DEFAULT_STALL_TIMEOUT
    stall_factor: float = DEFAULT_STALL_FACTOR
    #: Fresh and transfer seeds per program (``--seed-batch``; ``None``: all in one): each
    #: batch is a run of its own, committable when it finishes. Rows depend on their own
    #: seed only, so it is not part of the comparison either.
    seed_batch: int | None = None
    #: Where finished runs' rows are kept and restored from (``--keep-rows``,
    #: :mod:`experiments.fair.keep`); not part of the comparison.
    keep_rows: str | None = None

    def entry(self, name) -> Entry:
        return next(e for e in self.entries if e.name == name)


def _sweep_run(env, name, args) -> Run:
    """Entry ``name``'s run on ``env`` at the sweep's tuned preset: the one Run the sweep's
    planner (:func:`cimppo_jax.sweep.plan`) resolves for it."""
    given = {
        f: getattr(args, f)
        for f in (
            "total_steps",
            "num_envs",
            "unroll_length",
            "num_minibatches",
            "num_eval_envs",
            "eval_episodes",
            "brax_backend",
            "backend",
        )
        if getattr(args, f, None) is not None
    }
    spec = sweep.SweepSpec(
        env=[env],
        penalty=[name],  # the entry's run label
        preset="tuned",
        no_progress=True,
        **given,
    )
    (run,) = sweep.plan(spec)
    return run


def run_options(
    num_updates: int,
    progress: bool = False,
    stall_timeout: float | None = DEFAULT_STALL_TIMEOUT,
    stall_factor: float = DEFAULT_STALL_FACTOR,
) -> RunOptions:
    """About 100 chunks (checkpoints) and :data:`EVALS_PER_RUN` evaluations per run; the
    stall watchdog's floor and factor (:mod:`cimppo_jax.runs.watchdog`)."""
    chunk = max(1, num_updates // 100)
    return RunOptions(
        chunk_updates=chunk,
        eval_every=max(chunk, num_updates // EVALS_PER_RUN),
        progress=progress,
        stall_timeout=stall_timeout,
        stall_factor=stall_factor,
    )


def entry_run(plan: Plan, entry: Entry, values, seeds, progress: bool = False) -> Run:
    """Entry ``entry``'s Run on its points ``values`` and ``seeds``: one program."""
    return dataclasses.replace(
        entry.run,
        seeds=seeds,
        grid={entry.field: list(values)},
        options=run_options(
            entry.config.num_updates, progress, plan.stall_timeout, plan.stall_factor
        ),
    )


def make_plan(args) -> Plan:
    """Every entry's validated config and grid; nothing is written or compiled."""
    if args.task is None:
        raise ValueError("--task is required (a Brax env or a Gymnasium task)")
    envs = sweep.expand_envs([args.task])
    if len(envs) != 1:
        raise ValueError(f"--task {args.task!r} names {len(envs)} tasks; give one")
    kind, env = envs[0]
    kind = sweep.trainer_of(kind, env, getattr(args, "backend", "auto"))
    names = [n for n in args.entries.split(",") if n]
    bad = [n for n in names if n not in ENTRIES]
    if bad or not names or len(set(names)) != len(names):
        raise ValueError(
            f"invalid --entries {args.entries!r}; valid choices are distinct names from "
            f"{list(ENTRIES)}"
        )
    run_order = names
    names = [n for n in ENTRIES if n in names]  # the protocol's order, whatever the run's
    grid_seeds = parse_seeds(args.grid_seeds, "--grid-seeds")
    fresh_seeds = parse_seeds(args.fresh_seeds, "--fresh-seeds")
    shared = sorted(set(grid_seeds) & set(fresh_seeds))
    if shared:
        raise ValueError(f"--fresh-seeds must be fresh: {shared} are also --grid-seeds")
    if args.total_steps is not None and args.total_steps < 1:
        raise ValueError(f"--total-steps must be >= 1, got {args.total_steps}")
    if args.total_steps is None:
        args.total_steps = DEFAULT_STEPS.get(env)
    for flag in ("num_eval_envs", "eval_episodes"):
        if getattr(args, flag) < 1:
            raise ValueError(f"--{flag.replace('_', '-')} must be >= 1, got {getattr(args, flag)}")
    grids = parse_grids(getattr(args, "grid", None), names)
    entries = []
    for name in names:
        field = ENTRIES[name][2]
        run = _sweep_run(env, name, args)
        values = grids.get(name) or tuple(float(v) for v in GRIDS[name])
        stack_hparams(run.config.hparams, grid_points({field: values}))  # every point is valid
        run = dataclasses.replace(
            run,
            seeds=grid_seeds,
            grid={field: values},
            options=run_options(run.config.num_updates),
        )
        entries.append(Entry(run))
    for e in entries:  # before --out exists; the runs place each row's envs on the devices
        get_trainer(kind).preflight(e.config, len(fresh_seeds))
    out = args.out or os.path.join("runs", f"fair-{env}")
    record = make_record(env, kind, grid_seeds, fresh_seeds, [e.run for e in entries])
    record = json.loads(json.dumps(record))
    stall = (
        getattr(args, "stall_timeout", DEFAULT_STALL_TIMEOUT),
        getattr(args, "stall_factor", DEFAULT_STALL_FACTOR),
    )
    check_stall_options(*stall)
    batch = getattr(args, "seed_batch", None)
    if batch is not None and batch < 1:
        raise ValueError(f"--seed-batch must be >= 1, got {batch}")
    keep_rows = getattr(args, "keep_rows", None)
    return Plan(
        env,
        kind,
        entries,
        grid_seeds,
        fresh_seeds,
        out,
        record,
        run_order,
        *stall,
        batch,
        keep_rows,
    )


def prepare_out(plan: Plan, resume: bool, argv) -> None:
    """Creates ``--out`` and its ``config.json``, or checks that the one there is this plan."""
    path = os.path.join(plan.out, "config.json")
    if os.path.exists(path):
        try:
            saved = normalise(analysis.load_json(path), path)
        except ValueError as e:
            raise ValueError(f"{e}; choose another --out") from None
        was = {k: v for k, v in saved.items() if k not in NOT_COMPARED}
        diffs = dict_diff(was, plan.record)
        if diffs:
            key, a, b = diffs[0]
            more = f" (and {len(diffs) - 1} more)" if len(diffs) > 1 else ""
            raise ValueError(
                f"{path} holds another comparison: {key} was {a!r}, now {b!r}{more}; "
                "choose another --out"
            )
        return
    if resume:
        raise FileNotFoundError(f"--resume: no comparison to continue in {plan.out!r}")
    if os.path.isdir(plan.out) and os.listdir(plan.out):
        raise FileExistsError(
            f"--out {plan.out!r} is not empty and holds no config.json; choose another --out"
        )
    os.makedirs(plan.out, exist_ok=True)
    analysis.write_json(
        path,
        {
            **plan.record,
            "command": " ".join(["python -m experiments.fair_comparison", *argv]),
            "versions": compat.versions(),
            "created": datetime.datetime.now().isoformat(timespec="seconds"),
        },
    )
