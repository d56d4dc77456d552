"""Running a planned sweep: its output directory (created once, resumed only when the same),
each run's training (the later ones compiled ahead), its summary, and the command that
continues it. :func:`run_sweep` is ``python -m experiments.sweep`` without its flags."""

from __future__ import annotations

import copy
import datetime
import json
import os
import threading

import jax

from cimppo_jax import analysis, compat
from cimppo_jax.ppo.grid import grid_points
from cimppo_jax.runs import default_loggers
from cimppo_jax.runs.configio import config_to_dict, dict_diff
from cimppo_jax.runs.loggers import LOGGERS
from cimppo_jax.sweep.plan import _get_at, grid_of, plan, records_of
from cimppo_jax.sweep.run import Run
from cimppo_jax.sweep.spec import Cell, SweepSpec, hyperparam_flags
from cimppo_jax.trainers import VideoRequest, get_trainer


def resume_diff(saved: dict, spec: SweepSpec, runs) -> list[str]:
    """How this sweep differs from the recorded one (``[]``: it may resume)."""
    records = records_of(runs)
    if "cells" in saved:  # the resolved configs: compare what runs
        was = {c["name"]: c for c in saved["cells"]}
        now = {c["name"]: c for c in records}
        if list(was) != list(now):
            return [f"runs: were {list(was)}, now {list(now)}"]
        return [
            f"{name}.{path}: was {a!r}, now {b!r}"
            for name in now
            for path, a, b in dict_diff(was[name], now[name])
        ]
    # Recorded before the configs were: compare the arguments. A flag now left to the
    # preset (None) stands for the value every run resolved it to.
    old = saved.get("args", {})
    now = json.loads(json.dumps(spec.comparable()))
    for name, _, path in hyperparam_flags():
        if now.get(name) is None and old.get(name) is not None:
            values = {_get_at(r.config, (*path, name)) for r in runs}
            if len(values) == 1:
                now[name] = values.pop()
    return [
        f"{k}: was {old.get(k)!r}, now {now.get(k)!r}"
        for k in sorted(now.keys() | old.keys())
        if old.get(k) != now.get(k)
    ]


def prepare_out_dir(spec: SweepSpec, runs) -> str:
    """Creates ``--out`` and its ``config.json`` (never reusing a non-empty one unless
    resuming the same sweep: the same runs with the same resolved configs)."""
    out = spec.out or os.path.join(
        "runs", "sweep-" + datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    )
    cfg_path = os.path.join(out, "config.json")
    saved = None
    if os.path.isdir(out) and os.listdir(out):
        if not spec.resume:
            raise FileExistsError(
                f"output directory {out!r} exists and is not empty; pass --resume to continue "
                "that sweep, or choose another --out"
            )
        if os.path.exists(cfg_path):
            saved = analysis.load_record(out)
            diff = resume_diff(saved, spec, runs)
            if diff:
                raise ValueError(
                    f"--resume with different settings than {cfg_path}: " + "; ".join(diff)
                )
    elif spec.resume:
        raise FileNotFoundError(f"--resume: nothing to resume in {out!r}")
    os.makedirs(out, exist_ok=True)
    records = records_of(runs)
    if saved is None:
        record = {
            "args": spec.comparable(),
            "command": " ".join(["python -m experiments.sweep", *spec.to_argv()]),
            "versions": compat.versions(),
            "created": datetime.datetime.now().isoformat(timespec="seconds"),
            "cells": records,
        }
        grid = grid_of(spec)  # every run's (one sweep, one grid)
        if grid:
            record["grid"] = {"axes": grid, "points": grid_points(grid)}
        analysis.write_json(cfg_path, record)
    elif "cells" not in saved:  # an older record: add what runs, keep everything it held
        analysis.write_json(cfg_path, {**saved, "cells": records})
        print(f"{cfg_path}: recorded the resolved config of every run")
    return out


def row_config(spec: SweepSpec, run: Run):
    """What the dashboards record of a row: ``row_config(ids, seed, point)`` is the run's
    name, kind, resolved config (the row's grid point set in it) and the sweep's flags."""
    base = config_to_dict(run.config)
    paths = {name: path for name, _, path in hyperparam_flags()}
    sweep, grid = spec.comparable(), {k: list(v) for k, v in run.grid.items()}

    def of(ids, seed, point):
        resolved = copy.deepcopy(base)
        for name, value in point.items():  # the swept fields, as the row trained them
            inner = resolved
            for key in paths[name]:
                inner = inner[key]
            inner[name] = value
        record = {"run": run.name, "kind": run.kind, "config": resolved, "sweep": sweep}
        return {**record, "grid": grid} if grid else record

    return of


def track_of(spec: SweepSpec, run: Run | Cell, out_dir) -> dict:
    """The :class:`~cimppo_jax.runs.loggers.WandbLogger` arguments of a run: its project
    and entity, one W&B run per row named after the run and grouped by it, ids derived
    from the output directory (its path and creation time), the run and the row, resumed
    on ``--resume``."""
    created = ""
    cfg_path = os.path.join(out_dir, "config.json")
    if os.path.exists(cfg_path):
        with open(cfg_path) as f:
            created = str(json.load(f).get("created", ""))
    project = spec.wandb_project or os.environ.get("WANDB_PROJECT") or "cimppo-jax"
    return {
        "project": project,
        "entity": spec.wandb_entity,
        "name": run.name,
        "group": run.name,
        "id_base": f"{os.path.realpath(out_dir)}\n{created}",
        "resume": spec.resume,
    }


def loggers_of(spec: SweepSpec, run: Run, out_dir):
    """The run's loggers: ``None`` (the loop's CSV and JSONL) unless a dashboard or a
    registered logger (``--logger``) is on."""
    if not (spec.track or spec.tensorboard or spec.logger):
        return None
    row = row_config(spec, run)
    grid = list(run.grid)
    loggers = default_loggers(
        out_dir,
        tensorboard=spec.tensorboard,
        track=track_of(spec, run, out_dir) if spec.track else None,
        config=row,
        grid=grid,
    )
    return loggers + [LOGGERS[name](out_dir, config=row, grid=grid) for name in spec.logger or ()]


def run_cell(spec: SweepSpec, run: Run, out_dir):
    """Trains one run's seeds into ``out_dir`` with its trainer (:mod:`cimppo_jax.trainers`);
    with ``--video``, one deterministic episode of its first row goes to ``videos/<run>``."""
    video = None
    if spec.video:
        stem = os.path.join(out_dir, "videos", run.name)
        video = VideoRequest(stem, run.name, run.seeds[0], run.points[0])
    # The loggers are built per run: the loop closes them when the run ends.
    return run.train(
        out_dir, resume=spec.resume, loggers=loggers_of(spec, run, out_dir), video=video
    )


#: How long a run waits for its programs compiling ahead (seconds) before it compiles them
#: itself: a compilation that never ends must not hold the sweep.
AHEAD_WAIT = 600.0


def compile_ahead(spec: SweepSpec, runs) -> list[threading.Event]:
    """Compiles, in one background thread and in order, the programs of every run after
    the first whose trainer can (:meth:`cimppo_jax.trainers.Trainer.precompile`); returns
    one event per run, set once its programs are compiled or its compilation failed (the
    run then compiles, and raises, by itself). Each run's compilation so overlaps the
    training of the runs before it, on a core they leave idle. A resumed sweep compiles
    nothing ahead: its finished runs need no programs.
    """
    ready = [threading.Event() for _ in runs]
    ahead, seen = [], set()
    for i, run in enumerate(runs):
        trainer = get_trainer(run.kind)
        # A run of the same static settings as an earlier one compiles nothing new.
        programs = (run.kind, jax.tree.structure(run.config)) if trainer.shares_programs else i
        if i > 0 and not spec.resume and trainer.can_precompile() and programs not in seen:
            ahead.append(i)
        seen.add(programs)
    for i in set(range(len(runs))) - set(ahead):
        ready[i].set()

    def work():
        for i in ahead:
            run = runs[i]
            try:
                get_trainer(run.kind).precompile(
                    run.config,
                    list(run.seeds),
                    chunk_lengths=run.chunk_lengths(),
                    **run.program_args(),
                )
            except Exception:  # noqa: BLE001 - the run meets the same error and reports it
                pass
            finally:
                ready[i].set()

    if ahead:
        threading.Thread(target=work, name="compile-ahead", daemon=True).start()
    return ready


def resume_command(argv, out_dir) -> str:
    """The command that continues this sweep: its flags, ``--resume`` and ``--out`` once."""
    kept, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--resume" or a.startswith("--out="):
            pass
        elif a == "--out":
            skip = True
        else:
            kept.append(a)
    return " ".join(["python -m experiments.sweep", *kept, "--resume", "--out", str(out_dir)])


def run_sweep(spec: SweepSpec, error=None) -> int:
    """Plans ``spec`` (every config validated), creates its output and trains every cell;
    ``error(message)`` reports a bad setting (default: raise it). Returns an exit code."""
    try:
        runs = plan(spec)
        out_dir = prepare_out_dir(spec, runs)
    except (ValueError, OSError, compat.IncompatibleVersionsError) as e:
        if error is None:
            raise
        error(str(e))  # OSError: FileExistsError, an unwritable --out, ...
    swept = list(grid_of(spec))
    points = len(grid_points(grid_of(spec)))
    grid = f" x {points} grid points" if points > 1 else ""
    print(f"sweep: {len(runs)} runs x {spec.seeds} seeds{grid} -> {out_dir}")
    cells = [Cell(r.kind, r.env, r.penalty, r.kernel) for r in runs]
    try:
        ready = compile_ahead(spec, runs)
        for run, compiled in zip(runs, ready, strict=True):
            compiled.wait(AHEAD_WAIT)  # else the run compiles what it needs by itself
            run_cell(spec, run, out_dir)
    except KeyboardInterrupt:
        print(f"stopped; continue with: {resume_command(spec.to_argv(), out_dir)}")
        analysis.summarize(out_dir, cells, swept=swept)
        return 130
    summary, comparisons = analysis.summarize(out_dir, cells, swept=swept)
    print("\n" + analysis.format_table(summary, comparisons))
    print(f"\nresults in {out_dir}/ (metrics.csv, summary.json, curves.png)")
    return 0
