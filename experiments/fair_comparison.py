"""An equal-tuning-budget comparison of Clip-, KL- and CIM-PPO on one task.

Examples::

    python -m experiments.fair_comparison --task inverted_pendulum
    python -m experiments.fair_comparison --task Pendulum-v1 --stage grid --out runs/fair-pend
    python -m experiments.fair_comparison --task inverted_double_pendulum \\
        --transfer-from runs/fair-inverted_pendulum
    python -m experiments.fair_comparison --out runs/fair-pend --report-only

The paper compares its CIM-PPO, with its own coefficient, against Clip- and KL-PPO at
Table III's constants (docs/PAPER.md, section 9). Here every entry gets the same tuning
budget instead: five points of its own coefficient (:data:`GRIDS`), everything else the
task's preset (:func:`experiments.sweep.cell_config`), identical across entries.

Entries (:data:`ENTRIES`): ``clip`` (epsilon), ``kl`` (the KL target ``d_targ``),
``cim_paper`` and ``cim_authors`` (alpha; the :mod:`cimppo_jax.penalties.cim` of those names).

Stages:

1. ``grid``: every point of every entry on the grid seeds (default 0, 1, 2). One entry's
   grid is one program on either backend (:func:`cimppo_jax.brax.runner.run_brax` or
   :func:`cimppo_jax.gym.runner.run_gym` with ``grid=``, :func:`_run_entry`).
   Each entry's best point is the one with the highest mean final deterministic evaluation
   return over the grid seeds (the ``eval_return`` of the last evaluation), ties broken by
   the area under the evaluation curve (:func:`eval_auc`); a diverged point ranks last.
   The picks and every point's score go to ``picks.json`` before any later stage starts,
   and are never rewritten.
2. ``fresh``: each entry's best point on the fresh seeds (default 100 to 104), same budget.
3. ``transfer`` (with ``--transfer-from DIR[,DIR]``): the 3 (``--transfer-points``) best grid
   points of each entry read from ``DIR/picks.json`` (a comparison on another task), on the
   fresh seeds. Written to ``transfer_picks.json`` before they run. ``--stage all`` runs it
   when the flag is given. Its report compares each entry at the source's best point with
   clip, paired by seed (the comparison chosen before the run).

Output in ``--out`` (default ``runs/fair-<task>``): ``config.json`` (the settings and every
entry's resolved config), ``grid/<entry>/``, ``fresh/<entry>/``,
``transfer/<source task>/<entry>/`` (each a run directory: ``metrics.csv``,
``checkpoints/``), ``picks.json``, ``transfer_picks.json``, and the report
(:func:`write_report`): ``report.md``, ``report.json``, ``plots/sensitivity.png``,
``plots/fresh_curves.png``. ``--report-only`` rebuilds the report from those files.

Diverging points: a non-finite loss or parameter in one row stops its whole program. That
run directory is then split (``split.json``): each of its points runs on its own in
``<run dir>/points/<field>=<value>/`` (a run directory each, resumable), and a point that
diverges alone gets a ``diverged.json`` there (the update it stopped at) while the other
points complete. A diverged point has no final return: it ranks last, and the report, its
tables, ``report.json`` (``status``, ``diverged``) and the sensitivity plot name it. The
rows its program logged before it stopped stay where they were, superseded.

Resuming: the same command again continues. A finished run is skipped (its rows hold every
point and seed at the last update); a stopped one continues from its checkpoint (the run
loop's resume). An ``--out`` whose ``config.json`` holds other settings is refused.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import os
import re
import sys
import time

import numpy as np

from cimppo_jax import analysis, compat
from cimppo_jax.analysis.aggregate import TASK_BOUNDS
from cimppo_jax.analysis.plots import plot_curves, sensitivity_plot
from cimppo_jax.analysis.stats import TIE_TOLERANCE, difference, t_interval
from cimppo_jax.ppo.grid import grid_points, stack_hparams
from cimppo_jax.runs.configio import config_to_dict, dict_diff
from cimppo_jax.runs.loop import RunOptions
from experiments import sweep

#: ``entry -> (sweep penalty, cim variant or None, swept field)``.
ENTRIES = {
    "clip": ("clip", None, "epsilon"),
    "kl": ("kl", None, "d_targ"),
    "cim_paper": ("cim", "paper", "alpha"),
    "cim_authors": ("cim", "authors", "alpha"),
}
#: The CIM weight: 5 points, geometric from 0.01 to 30 (2 significant digits).
ALPHA_GRID = tuple(float(f"{a:.2g}") for a in np.geomspace(0.01, 30.0, 5))
#: Each entry's points of its own coefficient: the same count for every entry.
GRIDS = {
    "clip": (0.05, 0.1, 0.2, 0.3, 0.5),
    "kl": (0.003, 0.01, 0.03, 0.1, 0.3),
    "cim_paper": ALPHA_GRID,
    "cim_authors": ALPHA_GRID,
}
#: Env steps per run where the protocol sets them; other tasks use their preset's.
DEFAULT_STEPS = {
    "inverted_pendulum": 1_000_000,
    "Pendulum-v1": 300_000,
    "inverted_double_pendulum": 5_000_000,
    "LunarLanderContinuous-v3": 1_000_000,
    "BipedalWalker-v3": 5_000_000,
}
#: The returns a task can have, where known: the sensitivity bands are clipped to them.
RETURN_RANGE = {"inverted_pendulum": (0.0, 1000.0), "Pendulum-v1": (-math.inf, 0.0)}
STAGES = ("grid", "fresh", "transfer", "all")
DEFAULT_GRID_SEEDS = (0, 1, 2)
DEFAULT_FRESH_SEEDS = (100, 101, 102, 103, 104)
#: Deterministic evaluations per run (about; the last update is always evaluated).
EVALS_PER_RUN = 10
#: Grid points of each entry a transfer runs by default (the source's best first).
TRANSFER_POINTS = 3
#: Settings of ``config.json`` that do not change what runs.
NOT_COMPARED = ("command", "versions", "created")
#: In a run directory whose program diverged: its points then run one at a time.
SPLIT_FILE = "split.json"
#: In a one-point run directory whose run diverged: the point's outcome (never rerun).
DIVERGED_FILE = "diverged.json"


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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        allow_abbrev=False,
        prog="python -m experiments.fair_comparison",
        description="Clip-, KL- and CIM-PPO with the same tuning budget: a grid of each "
        "entry's own coefficient, the best point on fresh seeds, the report.",
    )
    p.add_argument("--task", default=None, help="a Brax env or a Gymnasium task (one)")
    p.add_argument(
        "--brax-backend",
        default=None,
        choices=list(sweep.BACKENDS),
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
    p.add_argument("--out", default=None, help="output directory (default: runs/fair-<task>)")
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
    g = p.add_argument_group("sizes (default: the preset's; the same for every entry)")
    g.add_argument("--num-envs", type=int, default=None)
    g.add_argument("--unroll-length", type=int, default=None)
    g.add_argument("--num-minibatches", type=int, default=None)
    g.add_argument("--num-eval-envs", type=int, default=16, help="Brax: evaluation episodes")
    g.add_argument("--eval-episodes", type=int, default=10, help="Gymnasium: evaluation episodes")
    p.add_argument("--no-progress", action="store_true", help="no per-run progress bars")
    return p


@dataclasses.dataclass
class Entry:
    """One entry of the comparison: its grid and the config every point shares."""

    name: str
    field: str
    values: tuple
    kernel: str
    config: object  # TrainConfig or GymTrainConfig, the preset's coefficient

    @property
    def ids(self) -> dict:
        return {"env": self.config.env, "penalty": self.name, "kernel": self.kernel}


@dataclasses.dataclass
class Plan:
    task: str
    kind: str  # "brax" or "gym"
    entries: list
    grid_seeds: list
    fresh_seeds: list
    out: str
    record: dict  # what config.json holds
    #: The order the entries run in (``--entries``'s); not part of the comparison.
    run_order: list = dataclasses.field(default_factory=list)

    def entry(self, name) -> Entry:
        return next(e for e in self.entries if e.name == name)


def _sweep_args(task, penalty, variant, args):
    # The sweep's own flags, so that its cell_config builds the config exactly as it does.
    argv = ["--env", task, "--penalty", penalty, "--preset", "tuned", "--no-progress"]
    if variant is not None:
        argv += ["--cim-variant", variant]
    for flag in (
        "total_steps",
        "num_envs",
        "unroll_length",
        "num_minibatches",
        "num_eval_envs",
        "eval_episodes",
        "brax_backend",
    ):
        value = getattr(args, flag, None)
        if value is not None:
            argv += ["--" + flag.replace("_", "-"), str(value)]
    return sweep.build_parser().parse_args(argv)


def run_options(num_updates: int, progress: bool = False) -> RunOptions:
    """About 100 chunks (checkpoints) and :data:`EVALS_PER_RUN` evaluations per run."""
    chunk = max(1, num_updates // 100)
    return RunOptions(
        chunk_updates=chunk,
        eval_every=max(chunk, num_updates // EVALS_PER_RUN),
        progress=progress,
    )


def make_plan(args) -> Plan:
    """Every entry's validated config and grid; nothing is written or compiled."""
    if args.task is None:
        raise ValueError("--task is required (a Brax env or a Gymnasium task)")
    envs = sweep.expand_envs([args.task])
    if len(envs) != 1:
        raise ValueError(f"--task {args.task!r} names {len(envs)} tasks; give one")
    kind, env = envs[0]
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
    entries = []
    for name in names:
        penalty, variant, field = ENTRIES[name]
        sargs = _sweep_args(env, penalty, variant, args)
        (cell,) = sweep.make_cells(sargs)
        config = sweep.cell_config(sargs, cell)
        values = tuple(float(v) for v in GRIDS[name])
        stack_hparams(config.hparams, grid_points({field: values}))  # every point is valid
        entries.append(Entry(name, field, values, cell[3], config))
    if kind == "gym":
        from cimppo_jax.gym.envs import env_spec

        env_spec(env, entries[0].config.max_episode_steps)  # a bounded Box action space
    else:
        from cimppo_jax.brax import mesh as parallel

        devices = parallel.make_mesh().size
        for e in entries:  # the runs place each row's envs over the devices
            parallel.check_divides("envs", len(fresh_seeds), e.config.num_envs, devices)
            sweep.build_brax_envs(e.config)  # loads on this install, before --out exists
    out = args.out or os.path.join("runs", f"fair-{env}")
    record = {
        "task": env,
        "kind": kind,
        "entries": names,
        "grids": {e.name: {"field": e.field, "values": list(e.values)} for e in entries},
        "grid_seeds": grid_seeds,
        "fresh_seeds": fresh_seeds,
        "configs": {e.name: config_to_dict(e.config) for e in entries},
        "num_updates": {e.name: e.config.num_updates for e in entries},
        "steps_per_update": {e.name: e.config.steps_per_update for e in entries},
        "options": {
            e.name: {
                k: v
                for k, v in dataclasses.asdict(run_options(e.config.num_updates)).items()
                if k != "progress"
            }
            for e in entries
        },
    }
    record = json.loads(json.dumps(record))
    return Plan(env, kind, entries, grid_seeds, fresh_seeds, out, record, run_order)


def prepare_out(plan: Plan, resume: bool, argv) -> None:
    """Creates ``--out`` and its ``config.json``, or checks that the one there is this plan."""
    path = os.path.join(plan.out, "config.json")
    if os.path.exists(path):
        saved = analysis.load_json(path)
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


# --- rows -------------------------------------------------------------------------------


def _f(v):
    return float(v) if v not in (None, "") else float("nan")


def point_of(row, field, values) -> int | None:
    """The index in ``values`` of a row's swept column (float32 on Brax), else ``None``."""
    v = _f(row.get(field))
    for i, x in enumerate(values):
        if np.isclose(v, x, rtol=1e-5, atol=0.0):
            return i
    return None


def _by_run(rows, field, values):
    # {(point index, seed): rows sorted by update}
    out = {}
    for r in rows:
        i = point_of(r, field, values)
        if i is not None:
            out.setdefault((i, int(r["seed"])), []).append(r)
    for rs in out.values():
        rs.sort(key=lambda r: int(r["update"]))
    return out


def point_dir(run_dir, field, value) -> str:
    """The run directory of one point of a split run: ``run_dir/points/<field>=<value>``."""
    return os.path.join(run_dir, "points", f"{field}={value:g}")


def is_split(run_dir) -> bool:
    """Whether ``run_dir``'s program diverged and its points run one at a time instead."""
    return os.path.exists(os.path.join(run_dir, SPLIT_FILE))


def runs_of(run_dir, field, values) -> list[tuple[str, list]]:
    """``[(directory, values)]``: where the rows of ``values`` are (see :func:`_run_entry`).

    The one program of ``run_dir``; once it is split, a run per point instead (the rows the
    program logged before it stopped are superseded, and kept).
    """
    if is_split(run_dir):
        return [(point_dir(run_dir, field, v), [v]) for v in values]
    return [(run_dir, list(values))]


def stage_rows(run_dir, field, values) -> list[dict]:
    """The rows of ``values`` in ``run_dir`` (its program's, or its points' runs)."""
    return [r for d, _ in runs_of(run_dir, field, values) for r in analysis.read_rows(d)]


def diverged_points(run_dir, field, values) -> dict:
    """``{index in values: record}`` of the points recorded as diverged (``diverged.json``)."""
    out = {}
    for d, vs in runs_of(run_dir, field, values):
        path = os.path.join(d, DIVERGED_FILE)
        if os.path.exists(path) and len(vs) == 1:
            record = analysis.load_json(path)
            out[list(values).index(vs[0])] = {
                k: record.get(k) for k in ("update", "updates_done", "message")
            }
    return out


def run_complete(run_dir, field, values, seeds, num_updates) -> bool:
    """Whether every point of ``values`` in ``run_dir`` is done: each seed's rows reach the
    last update, or the point is recorded as diverged."""
    runs = _by_run(stage_rows(run_dir, field, values), field, values)
    diverged = diverged_points(run_dir, field, values)
    return all(
        i in diverged
        or all((i, s) in runs and int(runs[(i, s)][-1]["update"]) >= num_updates for s in seeds)
        for i in range(len(values))
    )


def eval_auc(steps, returns) -> float:
    """The area under the evaluation curve over the steps it spans, per step.

    ``trapz(returns, steps) / (steps[-1] - steps[0])``: the mean evaluation return over
    training (a single evaluation: that return; none: NaN). Training starts at no
    evaluation, so the area starts at the first one.
    """
    s, r = np.asarray(steps, float), np.asarray(returns, float)
    ok = np.isfinite(s) & np.isfinite(r)
    s, r = s[ok], r[ok]
    if s.size == 0:
        return float("nan")
    if s.size == 1 or s[-1] == s[0]:
        return float(r[-1])
    return float(np.sum((r[1:] + r[:-1]) / 2 * np.diff(s)) / (s[-1] - s[0]))


def _mean_ci(values: dict):
    v = np.asarray([x for x in values.values() if np.isfinite(x)], float)
    mean = float(v.mean()) if v.size else float("nan")
    return mean, list(t_interval(v))


def point_stats(rows, field, values, seeds, num_updates, diverged=None) -> list[dict]:
    """Per point of ``values``: its seeds' final evaluation, area under the curve, KL.

    ``final``, ``auc``, ``approx_kl``: ``{seed: value}``; a seed's final return is its last
    evaluation, ``approx_kl`` its mean over the logged updates. ``*_mean`` and ``*_ci95``
    (Student t, :func:`cimppo_jax.analysis.stats.t_interval`) are over the seeds;
    ``complete`` says whether every seed reached ``num_updates``. ``diverged``
    (``{index: record}``, :func:`diverged_points`): those points went non-finite and
    stopped, so they have no final return nor area (``diverged`` holds the record,
    ``None`` elsewhere). ``status``: ``"complete"``, ``"diverged"`` or ``"running"``.
    """
    runs = _by_run(rows, field, values)
    diverged = diverged or {}
    out = []
    for i, value in enumerate(values):
        final, auc, kl, done = {}, {}, {}, []
        for s in seeds:
            rs = runs.get((i, s), [])
            done.append(int(rs[-1]["update"]) if rs else 0)
            ev = [(_f(r["step"]), _f(r["eval_return"])) for r in rs if r.get("eval_return")]
            if ev and i not in diverged:  # a stopped run has no final return
                final[s] = ev[-1][1]
                auc[s] = eval_auc(*zip(*ev, strict=True))
            k = np.array([_f(r.get("approx_kl")) for r in rs])
            if np.isfinite(k).any():
                kl[s] = float(np.nanmean(k))
        fm, fci = _mean_ci(final)
        am, aci = _mean_ci(auc)
        km, kci = _mean_ci(kl)
        complete = min(done) >= num_updates and len(final) == len(seeds)
        status = "diverged" if i in diverged else "complete" if complete else "running"
        out.append(
            {
                "value": value,
                "final": final,
                "final_mean": fm,
                "final_ci95": fci,
                "auc": auc,
                "auc_mean": am,
                "auc_ci95": aci,
                "approx_kl": kl,
                "approx_kl_mean": km,
                "approx_kl_ci95": kci,
                "updates_done": min(done),
                "complete": complete,
                "status": status,
                "diverged": diverged.get(i),
            }
        )
    return out


def rank(points: list[dict]) -> list[dict]:
    """``points`` best first: by mean final return, then area under the curve; NaN last,
    diverged points after every other (the later they stopped, the better)."""

    def key(p):
        f, a = p["final_mean"], p["auc_mean"]
        stopped = -p["updates_done"] if p.get("diverged") else 0
        return (
            bool(p.get("diverged")),
            stopped,
            -f if np.isfinite(f) else math.inf,
            -a if np.isfinite(a) else math.inf,
        )

    return sorted(points, key=key)


# --- running ----------------------------------------------------------------------------


def _train(kind, config, seeds, grid, run_dir, ids, options) -> None:
    # One program: every point of ``grid`` x seed a row, resumed from its checkpoint.
    if kind == "brax":
        from cimppo_jax.brax.runner import run_brax

        run_brax(config, seeds, out_dir=run_dir, ids=ids, resume=True, options=options, grid=grid)
    else:
        from cimppo_jax.gym.runner import run_gym

        run_gym(config, seeds, out_dir=run_dir, ids=ids, resume=True, options=options, grid=grid)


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


def _run_entry(kind, config, seeds, field, values, run_dir, ids, options):
    """Trains every point of ``values`` x ``seeds`` of ``config`` into ``run_dir``.

    One program on either backend (``grid={field: values}``): rows point-major, a column
    per swept field. A non-finite loss or parameter in any row stops that program
    (``NonFiniteError``); the run is then split (:data:`SPLIT_FILE`): every point runs on
    its own in :func:`point_dir`, resumable, and a point that diverges alone is recorded
    there as diverged (:data:`DIVERGED_FILE`, with the update it stopped at) while the
    others complete. A one-point run that diverges is recorded as diverged where it is.
    A finished or diverged point is not rerun.
    """
    num_updates = config.num_updates
    if not is_split(run_dir):
        if os.path.exists(os.path.join(run_dir, DIVERGED_FILE)):
            return
        try:
            _train(kind, config, seeds, {field: list(values)}, run_dir, ids, options)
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
            _train(kind, config, seeds, {field: [value]}, d, ids, options)
        except FloatingPointError as e:
            r = _record_divergence(d, field, value, e)
            print(f"{field}={value:g} diverged at update {r['update']}: {e}", flush=True)


def _eta(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "unknown"
    return f"{seconds / 60:.1f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def run_stage(plan: Plan, stage: str, jobs, progress: bool) -> dict:
    """Runs ``jobs`` (``[(label, entry, values, seeds, run_dir)]``), one stage-level line per
    run started and finished (env-steps/s, the stage's ETA). Returns ``{label: rate}``."""
    if plan.run_order:  # --entries's order (a stable sort: sources stay in theirs)
        jobs = sorted(jobs, key=lambda j: plan.run_order.index(j[1].name))
    total = [
        len(v) * len(s) * e.config.num_updates * e.config.steps_per_update for _, e, v, s, _ in jobs
    ]
    done_steps, busy, rates = 0, 0.0, {}
    for n, ((label, entry, values, seeds, run_dir), steps) in enumerate(
        zip(jobs, total, strict=True), start=1
    ):
        tag = f"[{stage} {n}/{len(jobs)}] {label}"
        num_updates = entry.config.num_updates
        if run_complete(run_dir, entry.field, values, seeds, num_updates):
            print(f"{tag}: finished earlier, skipped ({run_dir})", flush=True)
            continue
        print(
            f"{tag}: {entry.field} {list(values)} x seeds {seeds}, "
            f"{num_updates * entry.config.steps_per_update:,} steps each -> {run_dir}",
            flush=True,
        )
        os.makedirs(run_dir, exist_ok=True)
        t0 = time.perf_counter()
        _run_entry(
            plan.kind,
            entry.config,
            seeds,
            entry.field,
            values,
            run_dir,
            entry.ids,
            run_options(num_updates, progress),
        )
        dt = time.perf_counter() - t0
        done_steps, busy = done_steps + steps, busy + dt
        rates[label] = steps / dt
        left = sum(total[n:]) / (done_steps / busy) if busy > 0 else float("nan")
        diverged = diverged_points(run_dir, entry.field, values)
        note = (
            "; diverged: " + ", ".join(f"{entry.field}={values[i]:g}" for i in sorted(diverged))
            if diverged
            else ""
        )
        print(
            f"{tag}: done in {dt:.0f} s, {steps / dt:,.0f} env-steps/s "
            f"(compile included){note}; stage ETA {_eta(left)}",
            flush=True,
        )
    return rates


def grid_scores(plan: Plan) -> dict:
    """``{entry: [point stats]}`` of the grid stage (see :func:`point_stats`)."""
    out = {}
    for e in plan.entries:
        run_dir = os.path.join(plan.out, "grid", e.name)
        out[e.name] = point_stats(
            stage_rows(run_dir, e.field, e.values),
            e.field,
            e.values,
            plan.grid_seeds,
            e.config.num_updates,
            diverged_points(run_dir, e.field, e.values),
        )
    return out


def write_picks(plan: Plan) -> dict:
    """``picks.json``: each entry's best grid point and its ranking, once the grid is done.

    A diverged point ranks last (``diverged``: the update it stopped at, else ``None``); an
    entry whose every point diverged has nothing to pick (ValueError). Never rewritten: a
    ``picks.json`` already there is what the later stages use.
    """
    path = os.path.join(plan.out, "picks.json")
    if os.path.exists(path):
        return analysis.load_json(path)
    scores = grid_scores(plan)
    short = [n for n, pts in scores.items() if any(p["status"] == "running" for p in pts)]
    if short:
        raise ValueError(
            f"the grid stage of {short} is not finished; run --stage grid first (in {plan.out!r})"
        )
    lost = [n for n, pts in scores.items() if all(p["diverged"] for p in pts)]
    if lost:
        raise ValueError(
            f"every grid point of {lost} diverged, so there is no best point to pick; "
            f"see the report in {plan.out!r} and choose another grid"
        )
    picks = {
        "task": plan.task,
        "seeds": plan.grid_seeds,
        "rule": "highest mean final deterministic evaluation return over the grid seeds; "
        "ties broken by the area under the evaluation curve",
        "entries": {},
    }
    for e in plan.entries:
        keys = ("value", "final_mean", "final_ci95", "auc_mean", "approx_kl_mean")
        ranking = [
            {
                **{k: p[k] for k in keys},
                "diverged": p["diverged"]["update"] if p["diverged"] else None,
            }
            for p in rank(scores[e.name])
        ]
        picks["entries"][e.name] = {
            "field": e.field,
            "best": ranking[0]["value"],
            "ranking": ranking,
        }
    analysis.write_json(path, picks)
    print(
        "picks: "
        + ", ".join(f"{n} {d['field']}={d['best']:g}" for n, d in picks["entries"].items())
        + f" -> {path}",
        flush=True,
    )
    return picks


def transfer_picks(plan: Plan, sources, points: int = TRANSFER_POINTS) -> dict:
    """``{source task: {entry: [values]}}``: the ``points`` best grid points of each entry
    in each source's ``picks.json`` (ValueError naming what is missing)."""
    out = {}
    for d in sources:
        picks = analysis.load_json(os.path.join(d, "picks.json"))
        task = picks.get("task")
        missing = [n for n in plan.record["entries"] if n not in picks.get("entries", {})]
        if missing:
            raise ValueError(f"--transfer-from {d!r}: its picks.json has no entries {missing}")
        if task in out:
            raise ValueError(f"--transfer-from names two comparisons of {task!r}")
        out[task] = {
            "source": os.fspath(d),
            "entries": {
                n: [p["value"] for p in picks["entries"][n]["ranking"] if not p.get("diverged")][
                    :points
                ]
                for n in plan.record["entries"]
            },
        }
        for n, values in out[task]["entries"].items():
            field = plan.entry(n).field
            if picks["entries"][n]["field"] != field:
                raise ValueError(
                    f"--transfer-from {d!r}: {n} swept {picks['entries'][n]['field']!r}, "
                    f"here {field!r}"
                )
            stack_hparams(plan.entry(n).config.hparams, grid_points({field: values}))
    return out


def write_transfer_picks(plan: Plan, picks: dict) -> None:
    """``transfer_picks.json`` (before the transfer runs); another one there is refused."""
    path = os.path.join(plan.out, "transfer_picks.json")
    if os.path.exists(path):
        saved = analysis.load_json(path)
        diffs = dict_diff(saved, json.loads(json.dumps(picks)))
        if diffs:
            key, a, b = diffs[0]
            raise ValueError(f"{path} holds other transfer points: {key} was {a!r}, now {b!r}")
        return
    analysis.write_json(path, picks)


# --- the report -------------------------------------------------------------------------


def _fmt(x, digits=1):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:,.{digits}f}"


def _ci(ci, digits=1):
    return f"[{_fmt(ci[0], digits)}, {_fmt(ci[1], digits)}]"


def _num_updates(record, name) -> int:
    return int(record["num_updates"][name])


def run_rate(programs, field) -> dict:
    """The measured speed of ``programs`` (each one program's rows, on its own clock):
    ``env_steps_per_s`` (all their env steps over their wall time, compilation included)
    and ``median_chunk_sps`` (per compiled chunk)."""
    steps = seconds = 0.0
    sps = []
    for rows in programs:
        last, wall = {}, 0.0
        for r in rows:
            key = (r.get(field), r["seed"])
            last[key] = max(last.get(key, 0.0), _f(r["step"]))
            wall = max(wall, _f(r["wall_time"]))
        steps, seconds = steps + float(sum(last.values())), seconds + wall
        sps += [_f(r.get("sps")) for r in rows]
    if not sps:
        return {"env_steps": 0, "wall_s": float("nan"), "env_steps_per_s": float("nan")}
    sps = np.array(sps)
    return {
        "env_steps": int(steps),
        "wall_s": seconds,
        "env_steps_per_s": steps / seconds if seconds > 0 else float("nan"),
        "median_chunk_sps": float(np.nanmedian(sps)) if np.isfinite(sps).any() else float("nan"),
    }


def stage_rate(run_dir, field, values) -> dict:
    """:func:`run_rate` of ``run_dir``: its program and, once split, its points' runs (the
    steps the program took before it stopped were spent too)."""
    programs = [analysis.read_rows(d) for d, _ in runs_of(run_dir, field, values)]
    if is_split(run_dir):
        programs.append(analysis.read_rows(run_dir))
    return run_rate(programs, field)


def _stage_points(run_dir, field, values, seeds, num_updates) -> list[dict]:
    return point_stats(
        stage_rows(run_dir, field, values),
        field,
        values,
        seeds,
        num_updates,
        diverged_points(run_dir, field, values),
    )


def versus_clip(points: dict, task_max, tol, names) -> tuple[dict, dict]:
    """``({"<n>-clip": difference}, {...})`` of the final returns and of the AUCs of each
    entry ``n`` of ``names`` against clip, paired by seed (:func:`difference`); ``points``:
    ``{entry: point}`` (:func:`point_stats`), only complete points compared. A tie at
    ``task_max`` decides nothing for the final returns; the AUC has no maximum to tie at."""
    final, auc = {}, {}
    clip = points.get("clip")
    if clip is None or not clip["complete"]:
        return final, auc
    for n in names:
        if n not in points or not points[n]["complete"]:
            continue
        for out, key, top in ((final, "final", task_max), (auc, "auc", None)):
            d = difference(points[n][key], clip[key], task_max=top, tie_tol=tol)
            d["direction"] = {"a > b": f"{n} > clip", "b > a": f"clip > {n}", None: None}[
                d["direction"]
            ]
            out[f"{n}-clip"] = d
    return final, auc


def _add_rate(report, name, run_dir, field, values) -> None:
    # A stage that has not run has no rows and no speed (and no row in the table).
    rate = stage_rate(run_dir, field, values)
    if rate["env_steps"]:
        report["rates"][name] = rate


def _first_points(entries: dict) -> dict:
    """``{entry: point}`` of a transfer's first points (the source's best: the comparison
    chosen before the run), each with its ``field``."""
    return {n: {"field": t["field"], **t["points"][0]} for n, t in entries.items()}


def build_report(out) -> dict:
    """The report's numbers, from the files in ``out`` (``config.json``, rows, picks)."""
    record = analysis.load_record(out)
    missing = [k for k in ("task", "grids", "entries", "configs") if k not in record]
    if missing:
        what = "a sweep's directory" if "cells" in record else "another kind of directory"
        raise ValueError(
            f"{out!r} is not a fair comparison's directory (its config.json has no "
            f"{missing[0]!r}: {what}); give the --out of an experiments.fair_comparison run"
        )
    task, grids = record["task"], record["grids"]
    report = {
        "task": task,
        "grid_seeds": record["grid_seeds"],
        "fresh_seeds": record["fresh_seeds"],
        "total_steps": {n: record["configs"][n]["total_steps"] for n in record["entries"]},
        "grid": {},
        "picks": None,
        "fresh": {},
        "differences": {},
        "auc_differences": {},
        "transfer": {},
        "transfer_differences": {},
        "rates": {},
    }
    for n in record["entries"]:
        run_dir, field, values = os.path.join(out, "grid", n), grids[n]["field"], grids[n]["values"]
        _add_rate(report, f"grid/{n}", run_dir, field, values)
        report["grid"][n] = {
            "field": field,
            "points": _stage_points(
                run_dir, field, values, record["grid_seeds"], _num_updates(record, n)
            ),
        }
    picks_path = os.path.join(out, "picks.json")
    if os.path.exists(picks_path):
        picks = analysis.load_json(picks_path)
        report["picks"] = {n: d["best"] for n, d in picks["entries"].items()}
        for n, best in report["picks"].items():
            run_dir, field = os.path.join(out, "fresh", n), grids[n]["field"]
            _add_rate(report, f"fresh/{n}", run_dir, field, [best])
            (p,) = _stage_points(
                run_dir, field, [best], record["fresh_seeds"], _num_updates(record, n)
            )
            if p["final"] or p["diverged"]:
                report["fresh"][n] = {"field": field, **p}
    bounds = TASK_BOUNDS.get(task)
    task_max, tol = (
        (None, 0.0) if bounds is None else (bounds[1], TIE_TOLERANCE * abs(bounds[1] - bounds[0]))
    )
    report["differences"], report["auc_differences"] = versus_clip(
        report["fresh"], task_max, tol, [n for n in report["fresh"] if n != "clip"]
    )
    tpath = os.path.join(out, "transfer_picks.json")
    if os.path.exists(tpath):
        for source, t in analysis.load_json(tpath).items():
            report["transfer"][source] = {}
            for n, values in t["entries"].items():
                run_dir, field = os.path.join(out, "transfer", source, n), grids[n]["field"]
                _add_rate(report, f"transfer/{source}/{n}", run_dir, field, values)
                report["transfer"][source][n] = {
                    "field": field,
                    "points": _stage_points(
                        run_dir, field, values, record["fresh_seeds"], _num_updates(record, n)
                    ),
                }
            first = _first_points(report["transfer"][source])
            final, auc = versus_clip(first, task_max, tol, [n for n in first if n != "clip"])
            report["transfer_differences"][source] = {"final": final, "auc": auc}
    report["verdict"] = verdict(report)
    return report


def _said(diffs: dict) -> str:
    """``"cim_paper -1.0 [-2.0, 0.1] (paired t, not decided: ...); ..."``."""
    said = []
    for pair, d in diffs.items():
        name = pair.split("-")[0]
        what = f"{name} {d['estimate']:+,.1f} {_ci(d['ci95'])} ({d['method']}, "
        what += f"decided: {d['direction']})" if d["decided"] else f"not decided: {d['reason']})"
        said.append(what)
    return "; ".join(said)


def _grid_ran(report) -> bool:
    return any(p["updates_done"] for g in report["grid"].values() for p in g["points"])


def verdict(report) -> str:
    """One paragraph, from the report's numbers: the picks, best vs best, the sensitivity,
    then the transfer of other tasks' points. A comparison that only ran a transfer says
    only that."""
    parts = [tuning_verdict(report)] if _grid_ran(report) or not report["transfer"] else []
    for source, entries in report["transfer"].items():
        parts.append(transfer_verdict(report, source, entries))
    return " ".join(parts)


def _best(k: int) -> str:
    return "best point" if k == 1 else f"{k} best points"


def transfer_verdict(report, source, entries) -> str:
    """The transfer of ``source``'s points: each entry at its best point of ``source``
    (the comparison chosen before the run), its best of them here, differences from clip."""
    task = report["task"]
    first = _first_points(entries)
    if any(p["status"] == "running" for t in entries.values() for p in t["points"]):
        done = sum(p["status"] != "running" for t in entries.values() for p in t["points"])
        total = sum(len(t["points"]) for t in entries.values())
        return f"The transfer of {source}'s points to {task} is not finished ({done}/{total})."
    seeds = report["fresh_seeds"]
    k = max(len(t["points"]) for t in entries.values())
    parts = [
        f"On {task}, {len(seeds)} fresh seeds, each entry at the {_best(k)} of {source} "
        f"(written down before the run). At {source}'s best point (mean final "
        "return, 95% t interval): "
        + ", ".join(
            f"{n} {p['field']}={p['value']:g} "
            + (
                f"diverged at update {p['diverged']['update']}"
                if p["diverged"]
                else f"{_fmt(p['final_mean'])} {_ci(p['final_ci95'])}"
            )
            for n, p in first.items()
        )
        + "."
    ]
    best = {n: rank(t["points"])[0] for n, t in entries.items()}
    if k > 1:
        parts.append(
            f"The best of the {k} here (picked on the same seeds, so an optimistic "
            "score, equally so for every entry): "
            + ", ".join(
                f"{n} {entries[n]['field']}={p['value']:g} {_fmt(p['final_mean'])}"
                for n, p in best.items()
            )
            + "."
        )
    diffs = report["transfer_differences"].get(source, {})
    if diffs.get("final"):
        parts.append(f"Differences from clip at {source}'s best points: " + _said(diffs["final"]))
        parts[-1] += "; in AUC per step: " + _said(diffs["auc"]) + "."
        parts += _outcomes(diffs["final"], diffs["auc"], f"With {source}'s settings", task)
    return " ".join(parts)


def _outcomes(final: dict, auc: dict, lead: str, task: str) -> list[str]:
    """Who beat Clip-PPO (decided differences only) in final return, then in AUC per step."""
    out = []
    for diffs, what in ((final, "in final return"), (auc, "in AUC per step")):
        if not diffs:
            continue
        won = [d["direction"] for d in diffs.values() if d["decided"]]
        better = [w.split(" > ")[0] for w in won if w.endswith("> clip")]
        worse = [w.split(" > ")[1] for w in won if w.startswith("clip >")]
        if better:
            out.append(f"{lead} {' and '.join(better)} beat Clip-PPO {what} on {task}.")
        if worse:
            out.append(f"{lead} Clip-PPO beat {' and '.join(worse)} {what} on {task}.")
        if not better and not worse:
            out.append(f"{lead} none is shown better or worse than Clip-PPO {what} on {task}.")
    return out


def tuning_verdict(report) -> str:
    """The grid, its picks and the best points on the fresh seeds, in one paragraph."""
    task = report["task"]
    grid = report["grid"]
    n_points = {n: len(g["points"]) for n, g in grid.items()}
    parts = [
        f"On {task}, each entry was tuned over {', '.join(f'{k} {n_points[k]}' for k in grid)} "
        f"points of its own coefficient on seeds {report['grid_seeds']}"
    ]
    spread = []
    for n, g in grid.items():
        means = [p["final_mean"] for p in g["points"] if np.isfinite(p["final_mean"])]
        if means:
            spread.append((max(means) - min(means), n))
    if len(spread) == 1:
        parts[-1] += f"; across its points the mean final return varied by {_fmt(spread[0][0])}"
    elif spread:
        spread.sort()
        parts[-1] += (
            "; across its points the mean final return varied least for "
            f"{spread[0][1]} ({_fmt(spread[0][0])}) and most for {spread[-1][1]} "
            f"({_fmt(spread[-1][0])})"
        )
    parts[-1] += "."
    lost = [
        f"{n} {g['field']}={p['value']:g} (update {p['diverged']['update']})"
        for n, g in grid.items()
        for p in g["points"]
        if p.get("diverged")
    ]
    if lost:
        parts.append(
            "Diverged (a non-finite loss or parameter stopped the run; ranked last): "
            + ", ".join(lost)
            + "."
        )
    if report["picks"] is None:
        parts.append("The grid stage is not finished: no point has been picked yet.")
        return " ".join(parts)
    fields = {n: g["field"] for n, g in grid.items()}
    parts.append(
        "The picks were "
        + ", ".join(f"{n} {fields[n]}={v:g}" for n, v in report["picks"].items())
        + "."
    )
    fresh = report["fresh"]
    if any(n not in fresh or fresh[n]["status"] == "running" for n in report["picks"]):
        parts.append("The fresh-seed stage is not finished.")
        return " ".join(parts)
    lost = [n for n in fresh if fresh[n]["diverged"]]
    if lost:
        parts.append(
            "On the fresh seeds the best point of "
            + ", ".join(f"{n} diverged at update {fresh[n]['diverged']['update']}" for n in lost)
            + "."
        )
    seeds = report["fresh_seeds"]
    order = sorted((n for n in fresh if n not in lost), key=lambda n: -fresh[n]["final_mean"])
    parts.append(
        f"On {len(seeds)} fresh seeds the best points reached (mean final return, 95% t "
        "interval) "
        + ", ".join(
            f"{n} {_fmt(fresh[n]['final_mean'])} {_ci(fresh[n]['final_ci95'])}" for n in order
        )
        + "."
    )
    diffs = report["differences"]
    said = _said(diffs)
    if said:
        parts.append("Differences from clip: " + said + ".")
        if report.get("auc_differences"):
            parts.append(
                "In area under the evaluation curve per step: "
                + _said(report["auc_differences"])
                + "."
            )
        parts += _outcomes(
            diffs, report.get("auc_differences", {}), "At an equal tuning budget", task
        )
    else:
        parts.append("Clip or no other entry ran, so nothing is compared with Clip.")
    return " ".join(parts)


def _point_table(points, field) -> list[str]:
    lines = [
        f"| {field} | seeds | final eval return (95% t) | AUC / step (95% t) "
        "| mean approx_kl | complete |",
        "|---:|---:|---|---|---:|:---:|",
    ]
    for p in points:
        if p.get("diverged"):
            lines.append(
                f"| {p['value']:g} | 0 | diverged | n/a | {_fmt(p['approx_kl_mean'], 4)} "
                f"| diverged at update {p['diverged']['update']} |"
            )
            continue
        lines.append(
            f"| {p['value']:g} | {len(p['final'])} "
            f"| {_fmt(p['final_mean'])} {_ci(p['final_ci95'])} "
            f"| {_fmt(p['auc_mean'])} {_ci(p['auc_ci95'])} | {_fmt(p['approx_kl_mean'], 4)} "
            f"| {'yes' if p['complete'] else 'no (update ' + str(p['updates_done']) + ')'} |"
        )
    return lines


def _safe(name: str) -> str:
    """A file-name part of a task name (``Pendulum-v1`` stays, ``a/b`` -> ``a_b``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)


def _difference_table(final: dict, auc: dict) -> list[str]:
    if not final:
        return []
    lines = [
        "",
        "| difference (paired by seed) | final return: estimate, 95% interval | decided "
        "| AUC / step: estimate, 95% interval | decided |",
        "|---|---|---|---|---|",
    ]

    def tag(d):
        return f"yes, {d['direction']}" if d["decided"] else f"no ({d['reason']})"

    for pair, d in final.items():
        a = auc.get(pair)
        auc_cells = f"{a['estimate']:+,.1f} {_ci(a['ci95'])} | {tag(a)}" if a else "n/a | n/a"
        lines.append(
            f"| {pair.replace('-', ' - ')} ({d['method']}) | {d['estimate']:+,.1f} "
            f"{_ci(d['ci95'])} | {tag(d)} | {auc_cells} |"
        )
    return lines


def report_markdown(report) -> str:
    task = report["task"]
    lines = [
        f"# Fair comparison on {task}",
        "",
        f"Grid seeds {report['grid_seeds']}, fresh seeds {report['fresh_seeds']}; env steps per "
        "run: " + ", ".join(f"{n} {s:,}" for n, s in report["total_steps"].items()) + ".",
        "Final return: the last deterministic evaluation. AUC / step: the area under the "
        "evaluation curve divided by the steps it spans (a mean return over training). "
        "approx_kl: the mean per-update approximate KL over training.",
        "",
        "## Verdict",
        "",
        report["verdict"],
        "",
    ]
    picks = report["picks"] or {}
    if _grid_ran(report) or not report["transfer"]:
        lines.append("## Grid (sensitivity: plots/sensitivity.png)")
        for n, g in report["grid"].items():
            best = f" (picked {g['field']}={picks[n]:g})" if n in picks else ""
            lines += ["", f"### {n}{best}", "", *_point_table(g["points"], g["field"])]
    if report["fresh"]:
        lines += [
            "",
            "## Best vs best on the fresh seeds (curves: plots/fresh_curves.png)",
            "",
            "| entry | point | seeds | final eval return (95% t) | AUC / step | mean approx_kl |",
            "|---|---|---:|---|---|---:|",
        ]
        for n, f in report["fresh"].items():
            if f.get("diverged"):
                lines.append(
                    f"| {n} | {f['field']}={f['value']:g} | 0 | diverged at update "
                    f"{f['diverged']['update']} | n/a | {_fmt(f['approx_kl_mean'], 4)} |"
                )
                continue
            lines.append(
                f"| {n} | {f['field']}={f['value']:g} | {len(f['final'])} | "
                f"{_fmt(f['final_mean'])} {_ci(f['final_ci95'])} | {_fmt(f['auc_mean'])} | "
                f"{_fmt(f['approx_kl_mean'], 4)} |"
            )
        lines += _difference_table(report["differences"], report.get("auc_differences", {}))
    for source, entries in report["transfer"].items():
        name = _safe(source)
        k = max(len(t["points"]) for t in entries.values())
        lines += [
            "",
            f"## Transfer: the {_best(k)} of {source}, fresh seeds "
            f"(plots/transfer_{name}.png, curves of the first points: "
            f"plots/transfer_{name}_curves.png)",
        ]
        for n, t in entries.items():
            lines += ["", f"### {n}", "", *_point_table(t["points"], t["field"])]
        diffs = report.get("transfer_differences", {}).get(source, {})
        if diffs.get("final"):
            lines += ["", f"Each entry at {source}'s best point (the first row above):"]
            lines += _difference_table(diffs["final"], diffs["auc"])
    if report["rates"]:
        lines += [
            "",
            "## Speed",
            "",
            "| run | env steps | wall (s) | env-steps/s (compile included) "
            "| median chunk steps/s |",
            "|---|---:|---:|---:|---:|",
        ]
        for name, r in report["rates"].items():
            lines.append(
                f"| {name} | {r['env_steps']:,} | {_fmt(r['wall_s'], 0)} | "
                f"{_fmt(r['env_steps_per_s'], 0)} | {_fmt(r.get('median_chunk_sps'), 0)} |"
            )
    return "\n".join(lines) + "\n"


def _sensitivity_lines(entries: dict) -> dict:
    """``{label: (values, finals [seeds, points])}`` of :func:`sensitivity_plot`, from
    ``{entry: {"field", "points"}}``. A diverged point has no final return: a gap in its
    line, named in the label."""
    lines = {}
    for n, g in entries.items():
        seeds = sorted({s for p in g["points"] for s in p["final"]})
        if seeds:
            mat = np.array([[p["final"].get(s, np.nan) for p in g["points"]] for s in seeds])
            lost = [f"{p['value']:g}" for p in g["points"] if p.get("diverged")]
            label = f"{n} ({g['field']}" + (f"; diverged at {', '.join(lost)})" if lost else ")")
            lines[label] = ([p["value"] for p in g["points"]], mat)
    return lines


def write_report(out) -> dict:
    """``report.json``, ``report.md`` and ``plots/`` of ``out``, from its files only."""
    report = build_report(out)
    plots = os.path.join(out, "plots")
    os.makedirs(plots, exist_ok=True)
    lines = _sensitivity_lines(report["grid"])
    if lines:
        sensitivity_plot(
            lines,
            os.path.join(plots, "sensitivity.png"),
            limits=RETURN_RANGE.get(report["task"]),
            title=f"{report['task']}: final deterministic evaluation return against each "
            "entry's coefficient",
        )
    fresh_rows = [
        r
        for n, f in report["fresh"].items()
        for r in stage_rows(os.path.join(out, "fresh", n), f["field"], [f["value"]])
    ]
    if fresh_rows:
        plot_curves(fresh_rows, os.path.join(plots, "fresh_curves.png"))
    for source, entries in report["transfer"].items():
        name = _safe(source)
        lines = _sensitivity_lines(entries)
        if lines:
            sensitivity_plot(
                lines,
                os.path.join(plots, f"transfer_{name}.png"),
                limits=RETURN_RANGE.get(report["task"]),
                title=f"{report['task']}: final return at {source}'s transferred points",
            )
        rows = []
        for n, t in entries.items():
            values = [p["value"] for p in t["points"]]
            run_dir = os.path.join(out, "transfer", source, n)
            rows += [
                r
                for r in stage_rows(run_dir, t["field"], values)
                if point_of(r, t["field"], values) == 0
            ]
        if rows:
            plot_curves(rows, os.path.join(plots, f"transfer_{name}_curves.png"))
    analysis.write_json(os.path.join(out, "report.json"), report)
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write(report_markdown(report))
    return report


# --- the command line -------------------------------------------------------------------


def run(
    plan: Plan, stage: str, transfer_from, progress: bool, transfer_points: int = TRANSFER_POINTS
) -> None:
    """The stages of ``stage`` in order; the picks are written before a later stage runs."""
    transfer = None
    if transfer_from:
        transfer = transfer_picks(plan, transfer_from, transfer_points)
    if stage in ("grid", "all"):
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
    if args.report_only:
        if args.out is None:
            parser.error("--report-only needs --out (a comparison's directory)")
        try:
            report = write_report(args.out)
        except (ValueError, OSError, KeyError) as e:
            parser.error(f"--report-only {args.out!r}: {e}")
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
        if sources:
            # readable and valid before anything is written
            transfer_picks(plan, sources, args.transfer_points)
        prepare_out(plan, args.resume, argv)
    except (ValueError, OSError, compat.IncompatibleVersionsError) as e:
        parser.error(str(e))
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


if __name__ == "__main__":
    sys.exit(main())
