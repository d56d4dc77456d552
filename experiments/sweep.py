"""Sweeps over tasks, penalties, kernels and seeds; results files, plots and a summary.

Examples::

    python -m experiments.sweep                      # a few-minute default, on Brax
    python -m experiments.sweep --env inverted_pendulum --penalty cim --kernel gaussian --seeds 4
    python -m experiments.sweep --env paper --penalty all --preset tuned --seeds 5
    python -m experiments.sweep --env Pendulum-v1 --penalty cim --alpha 0.5 --actor-lr 3e-4
    python -m experiments.sweep --env inverted_pendulum --penalty cim --alpha 0.1 1 10 --seeds 3

Brax tasks run on the fused trainer (seeds vmapped in one program); Gymnasium Box2D tasks
run on the host adapter (seeds stepped together, the update vmapped over them). Every
traced hyper-parameter of :class:`~cimppo_jax.ppo.config.Hyperparams` and
:class:`~cimppo_jax.PenaltyConfig` has a flag (``--actor-lr``, ``--alpha``, ...; default:
the preset's value), generated from the fields, for both backends.

A hyper-parameter flag given several values (``--alpha 0.1 1 10``, ``--epsilon 0.1 0.2``)
sweeps them: the Cartesian product of all such flags is a grid
(:mod:`cimppo_jax.ppo.grid`) that every run trains in one program, each grid point x seed
a row, with a ``metrics.csv`` column per swept field; the tables, comparisons and curves
have one entry per point. Every value is validated before ``--out`` is created.

Output in ``--out``: ``config.json`` (the arguments and the resolved config of every run,
which :mod:`experiments.evaluate` rebuilds the runs from), ``metrics.csv`` (+
``metrics.jsonl``), ``summary.json``, ``curves.png`` (+ ``curves_episodes.png`` for the
Gymnasium tasks), ``checkpoints/`` for ``--resume`` and, with ``--video``, ``videos/``.
Every run's config is built (validated) before ``--out`` is created.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import re
import sys

from cimppo_jax import analysis, compat
from cimppo_jax.brax.presets import brax_config
from cimppo_jax.brax.trainer import BACKENDS, brax_env_names
from cimppo_jax.divergences.kernels import KERNELS, SIGMA_RULES
from cimppo_jax.gym.envs import (
    PAPER_ALIAS,
    PAPER_TASKS,
    VECTOR_MODES,
    env_spec,
    is_gym_env,
    paper_kernel,
)
from cimppo_jax.gym.envs import expand_envs as expand_gym_envs
from cimppo_jax.gym.presets import make_config
from cimppo_jax.penalties import PAPER_PENALTIES
from cimppo_jax.penalties.cim import CIM_VARIANTS, cim_variant
from cimppo_jax.penalties.config import PENALTIES, PenaltyConfig
from cimppo_jax.ppo.config import Hyperparams
from cimppo_jax.ppo.grid import grid_points, stack_hparams
from cimppo_jax.runs import default_loggers
from cimppo_jax.runs.configio import config_to_dict, dict_diff, field_docs, traced_fields
from cimppo_jax.runs.loop import RunOptions

DEFAULT_BRAX_KERNEL = "gaussian"
#: Flags that do not change results: a resumed run may differ in them.
RUN_ONLY_FLAGS = ("resume", "no_progress", "tensorboard", "track", "devices", "placement", "argv")
#: The config classes whose traced numbers get a flag each, and where a run's config holds
#: them (``config.hparams``, ``config.hparams.penalty``).
TRACED = ((Hyperparams, ("hparams",)), (PenaltyConfig, ("hparams", "penalty")))


def hyperparam_flags() -> list[tuple[str, type, tuple[str, ...]]]:
    """``[(field, class, path)]``: one flag ``--field-name`` per traced field of ``TRACED``."""
    out, seen = [], {}
    for cls, path in TRACED:
        for name in traced_fields(cls):
            if name in seen:  # two classes with one field name: one flag cannot set both
                raise ValueError(f"field {name!r} is in both {seen[name]} and {cls.__name__}")
            seen[name] = cls.__name__
            out.append((name, cls, path))
    return out


def _plain_text(doc: str) -> str:
    # Sphinx roles and literals read badly in --help; argparse formats '%'.
    doc = re.sub(r":\w+:`~?([^`]+)`", r"\1", doc).replace("``", "")
    return doc.rstrip(".").replace("%", "%%")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m experiments.sweep",
        description="Train PPO variants (clip, kl, cim) over tasks and seeds.",
        allow_abbrev=False,  # a prefix is an error, not another flag (--device is not --devices)
    )
    p.add_argument(
        "--env",
        nargs="+",
        default=["inverted_pendulum"],
        help="Brax env names and/or Gymnasium tasks (e.g. Pendulum-v1, "
        "LunarLanderContinuous-v2); 'paper' = the paper's four tasks",
    )
    p.add_argument(
        "--penalty",
        nargs="+",
        default=["all"],
        help=f"one or more of {list(PENALTIES)}, or 'all' (the paper's {list(PAPER_PENALTIES)})",
    )
    p.add_argument(
        "--kernel",
        nargs="+",
        default=None,
        help=f"CIM kernel(s) from {list(KERNELS)}; default: the paper's kernel "
        f"for Box2D tasks, {DEFAULT_BRAX_KERNEL} for Brax",
    )
    p.add_argument("--seeds", type=int, default=2, help="number of seeds (S, S+1, ..., S+N-1)")
    p.add_argument(
        "--seed", "--seed-offset", dest="seed_offset", type=int, default=0, help="first seed S"
    )
    p.add_argument(
        "--total-steps",
        type=int,
        default=None,
        help="env steps per run, at least one update (default: the preset's; 500k for the "
        "no-flag run)",
    )
    p.add_argument(
        "--preset",
        default="tuned",
        choices=["tuned", "paper"],
        help="hyper-parameter preset of the Box2D tasks",
    )
    p.add_argument("--out", default=None, help="output directory (default: runs/sweep-<time>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    size_rule = (
        "the preset's minibatch count is kept (a full-batch preset stays full-batch) "
        "unless --num-minibatches is given; it must divide num-envs x unroll-length"
    )
    p.add_argument(
        "--num-envs", type=int, default=None, help=f"override the preset's env count; {size_rule}"
    )
    p.add_argument(
        "--unroll-length",
        type=int,
        default=None,
        help=f"override the preset's unroll length; {size_rule}",
    )
    p.add_argument(
        "--num-minibatches",
        type=int,
        default=None,
        help="override the preset's minibatches per epoch",
    )
    p.add_argument(
        "--brax-backend",
        default=None,
        choices=list(BACKENDS),
        help="Brax physics backend (default: the preset's, cimppo_jax/brax/presets.py)",
    )
    p.add_argument(
        "--env-block",
        type=int,
        default=None,
        help="Brax: the most env rows one physics call steps, seeds included (default: the "
        "measured size for the platform, cimppo_jax/brax/blocking.py; 0: unblocked)",
    )
    p.add_argument(
        "--cim-variant",
        default="paper",
        choices=list(CIM_VARIANTS),
        help="named CIM form (cimppo_jax.penalties.cim): 'paper' (sqrt CIM, the task's kernel, "
        "alpha 1), 'authors' (their CIM-1: squared gaussian, alpha 5), 'authors2' (their "
        "CIM-2), 'samples'; --kernel, --alpha, --sigma, --squared, --estimator override it",
    )
    p.add_argument("--sigma-rule", default="fixed", choices=list(SIGMA_RULES))
    p.add_argument(
        "--estimator", default=None, choices=["params", "samples"], help="(default: the variant's)"
    )
    p.add_argument(
        "--squared",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="penalise CIM^2 (default: the variant's)",
    )
    p.add_argument(
        "--chunk-updates",
        type=int,
        default=None,
        help="updates per compiled call / checkpoint (default: about 1%% of the run)",
    )
    p.add_argument(
        "--eval-every",
        type=int,
        default=None,
        help="deterministic evaluation every N updates (default: about 5 per run)",
    )
    p.add_argument(
        "--num-eval-envs",
        type=int,
        default=16,
        help="episodes per deterministic evaluation (Brax tasks)",
    )
    p.add_argument("--tensorboard", action="store_true", help="also log to TensorBoard")
    p.add_argument(
        "--track",
        default=None,
        metavar="PROJECT",
        help="also log to this Weights & Biases project (pip install 'cimppo-jax[track]'; "
        "WANDB_MODE=offline works without an account)",
    )
    p.add_argument(
        "--devices",
        type=int,
        default=None,
        help="Brax: devices of the mesh to train on (default: all local devices)",
    )
    p.add_argument(
        "--placement",
        default="envs",
        choices=["envs", "seeds"],
        help="Brax, several devices: split each run's envs, or the seeds, over them",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    g = p.add_argument_group("hyper-parameters (each defaults to the preset's value)")
    for name, cls, _ in hyperparam_flags():
        doc = field_docs(cls).get(name, f"{cls.__name__}.{name}")
        g.add_argument(
            "--" + name.replace("_", "-"),
            type=float,
            nargs="+",
            default=None,
            metavar="X",
            help=f"{_plain_text(doc)} ({cls.__name__}.{name}; several values: a grid)",
        )
    g = p.add_argument_group("Gymnasium tasks")
    g.add_argument(
        "--gym-vector",
        default="sync",
        choices=list(VECTOR_MODES),
        help="step the Gymnasium envs in this process (sync) or in worker processes (async)",
    )
    g.add_argument(
        "--eval-episodes",
        type=int,
        default=10,
        help="deterministic episodes per evaluation and seed (Gymnasium tasks)",
    )
    g.add_argument(
        "--video",
        action="store_true",
        help="save a GIF of one deterministic episode per run in <out>/videos/",
    )
    return p


def expand_envs(names):
    """``[(kind, env)]`` with kind ``"brax"`` or ``"gym"``; unknown names raise ValueError.

    A Gymnasium paper id is mapped to its current id with a one-line notice; ``"paper"``
    is the paper's four tasks.
    """
    brax_names = brax_env_names()
    out = []
    for name in names:
        if name in brax_names:
            out.append(("brax", name))
        elif name == PAPER_ALIAS or is_gym_env(name):
            out.extend(("gym", g) for g in expand_gym_envs([name]))
        else:
            raise ValueError(
                f"unknown env {name!r}; valid choices are Brax envs {brax_names}, "
                f"Gymnasium tasks {list(PAPER_TASKS)} or {PAPER_ALIAS!r}"
            )
    return list(dict.fromkeys(out))


def expand_penalties(names):
    if names == ["all"] or "all" in names:
        return list(PAPER_PENALTIES)
    for n in names:
        if n not in PENALTIES:
            raise ValueError(f"unknown penalty {n!r}; valid choices are {list(PENALTIES)} or 'all'")
    return list(dict.fromkeys(names))


def make_cells(args):
    """The ``(kind, env, penalty, kernel)`` runs of the sweep (names checked, no config)."""
    envs = expand_envs(args.env)
    penalties = expand_penalties(args.penalty)
    for k in args.kernel or []:
        if k not in KERNELS:
            raise ValueError(f"unknown kernel {k!r}; valid choices are {list(KERNELS)}")
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    if args.total_steps is not None and args.total_steps < 1:
        raise ValueError(f"--total-steps must be >= 1, got {args.total_steps}")
    cells = []
    for kind, env in envs:
        if args.kernel:
            kernels = list(args.kernel)
        elif kind == "gym":
            kernels = [paper_kernel(env)]
        else:
            kernels = [DEFAULT_BRAX_KERNEL]
        for pen in penalties:
            # The kernel only matters for CIM; the other penalties run once, labelled with
            # the first kernel so that every row of metrics.csv has one.
            if pen != "cim":
                cells.append((kind, env, pen, kernels[0]))
                continue
            fixed = CIM_VARIANTS[args.cim_variant].get("kernel")  # e.g. the authors' gaussian
            for kern in args.kernel or ([fixed] if fixed else kernels):
                cells.append((kind, env, cim_label(args.cim_variant), kern))
    return cells


def cim_label(variant: str) -> str:
    """The penalty column of a CIM variant's runs: ``cim`` (the paper's) or ``cim_<variant>``."""
    return "cim" if variant == "paper" else f"cim_{variant}"


def penalty_of(args, penalty: str, kernel: str) -> PenaltyConfig:
    """The cell's penalty: a CIM variant, or a penalty's Table III constants; the explicit
    static flags (``--sigma-rule``, ``--estimator``, ``--squared``) applied on top."""
    if penalty == cim_label(args.cim_variant):
        config = cim_variant(args.cim_variant, kernel=kernel)
    else:
        config = PenaltyConfig(penalty=penalty, kernel=kernel)
    changes = {"sigma_rule": args.sigma_rule}
    if args.estimator is not None:
        changes["estimator"] = args.estimator
    if args.squared is not None:
        changes["squared"] = args.squared
    return config.replace(**changes)


def _replace_at(obj, path, changes):
    # dataclasses.replace re-runs __post_init__: every change is validated.
    if not path:
        return dataclasses.replace(obj, **changes)
    inner = _replace_at(getattr(obj, path[0]), path[1:], changes)
    return dataclasses.replace(obj, **{path[0]: inner})


def _get_at(obj, path):
    for name in path:
        obj = getattr(obj, name)
    return obj


def resize(config, num_envs=None, unroll_length=None, num_minibatches=None):
    """``config`` with another env count, unroll length or minibatch count (either backend).

    One rule for both: the preset's minibatch count is kept unless ``num_minibatches`` is
    given, and must divide the new batch (``num_envs x unroll_length``); the budget is at
    least one update.
    """
    if num_envs is None and unroll_length is None and num_minibatches is None:
        return config
    # `is None`, not `or`: an explicit 0 is an error, never the preset's value.
    n = config.num_envs if num_envs is None else num_envs
    t = config.unroll_length if unroll_length is None else unroll_length
    m = config.ppo.num_minibatches if num_minibatches is None else num_minibatches
    if n < 1 or t < 1 or m < 1:
        raise ValueError(
            f"--num-envs {n}, --unroll-length {t} and --num-minibatches {m} must be >= 1"
        )
    batch = n * t
    if batch % m:
        whose = "" if num_minibatches else " (the preset's; set --num-minibatches)"
        raise ValueError(
            f"--num-envs {n} x --unroll-length {t} = {batch} transitions do not "
            f"split into {m} minibatches{whose}"
        )
    steps_per_update = config.steps_per_update // (config.num_envs * config.unroll_length) * batch
    return dataclasses.replace(
        config,
        num_envs=n,
        unroll_length=t,
        total_steps=max(config.total_steps, steps_per_update),
        ppo=dataclasses.replace(config.ppo, num_minibatches=m),
    )


def cell_config(args, cell):
    """The validated config (``TrainConfig`` or ``GymTrainConfig``) of one sweep cell.

    The preset of the cell's backend, then the same flags on either: the size rule of
    :func:`resize`, the penalty's choices, and every hyper-parameter flag that was given.
    """
    kind, env, penalty, kernel = cell
    pen = penalty_of(args, penalty, kernel)
    if kind == "brax":
        config = brax_config(
            env,
            pen,
            total_steps=args.total_steps,
            backend=args.brax_backend,
            num_eval_episodes=args.num_eval_envs,
        )
        if args.env_block is not None:
            config = dataclasses.replace(config, env_block=args.env_block)
    else:
        config = make_config(
            args.preset,
            env,
            pen.penalty,
            kernel,
            total_steps=args.total_steps,
            vector=args.gym_vector,
            num_eval_episodes=args.eval_episodes,
        )
    config = resize(config, args.num_envs, args.unroll_length, args.num_minibatches)
    if args.total_steps is not None:  # of the resized updates, at least one
        steps = max(args.total_steps, config.steps_per_update)
        config = dataclasses.replace(config, total_steps=steps)
    config = _replace_at(config, ("hparams",), {"penalty": pen})
    for cls, path in TRACED:
        given = {}
        for n in traced_fields(cls):
            values = flag_values(args, n)
            for v in values or ():  # each value on its own, so an error names it
                try:
                    _replace_at(config, path, {n: v})
                except ValueError as e:
                    raise ValueError(f"{flag_name(n)} {v:g}: {e}") from None
            if values is not None and len(values) == 1:
                given[n] = values[0]
        if given:
            config = _replace_at(config, path, given)
    grid = grid_of(args)
    if grid:  # every point as a whole (each value is valid alone, as checked above)
        stack_hparams(config.hparams, grid_points(grid))
    return config


def flag_name(field: str) -> str:
    return "--" + field.replace("_", "-")


def flag_values(args, field: str) -> list[float] | None:
    """The values given to a hyper-parameter flag (``None``: not given, the preset's)."""
    v = getattr(args, field)
    if v is None:
        return None
    return [float(x) for x in v] if isinstance(v, (list, tuple)) else [float(v)]


def grid_of(args) -> dict[str, list[float]]:
    """``{field: values}`` of the hyper-parameter flags given several values, in flag order:
    the grid every run of the sweep trains (``{}``: none). A value given twice is an error."""
    grid = {}
    for name, _, _ in hyperparam_flags():
        values = flag_values(args, name)
        if values is None or len(values) < 2:
            continue
        twice = sorted({v for v in values if values.count(v) > 1})
        if twice:
            raise ValueError(f"{flag_name(name)} lists {twice[0]:g} more than once")
        grid[name] = values
    return grid


def normalize_flags(args) -> None:
    """One value of a hyper-parameter flag as a number (as recorded before grids existed),
    several as a list."""
    for name, _, _ in hyperparam_flags():
        values = flag_values(args, name)
        if values is not None:
            setattr(args, name, values[0] if len(values) == 1 else values)


def seeds_of(args) -> list[int]:
    return list(range(args.seed_offset, args.seed_offset + args.seeds))


def run_options(args, num_updates) -> RunOptions:
    chunk = args.chunk_updates or max(1, num_updates // 100)
    # An evaluation runs whole episodes without learning: about 5 per run keeps it cheap.
    every = args.eval_every if args.eval_every is not None else max(chunk, num_updates // 5)
    return RunOptions(
        chunk_updates=chunk,
        eval_every=every,
        progress=not args.no_progress,
        tensorboard=args.tensorboard,
    )


def cell_name(cell) -> str:
    """The run's name: its checkpoint directory under ``checkpoints/``."""
    return "_".join(cell[1:])


def cell_record(args, cell, config) -> dict:
    """What ``config.json`` holds of one run: its ids, seeds, options and resolved config."""
    kind, env, penalty, kernel = cell
    options = dataclasses.asdict(run_options(args, config.num_updates))
    for key in ("progress", "tensorboard"):  # how it is shown, not what runs
        options.pop(key)
    record = {
        "name": cell_name(cell),
        "kind": kind,
        "env": env,
        "penalty": penalty,
        "kernel": kernel,
        "seeds": seeds_of(args),
        "options": options,
        "config": config_to_dict(config),
    }
    grid = grid_of(args)
    if grid:  # the swept fields' values override the config's, point by point
        record["grid"] = grid
        record["grid_points"] = grid_points(grid)
    return record


def plan(args):
    """``(cells, configs, records)`` of the sweep, every config built (validated)."""
    normalize_flags(args)
    cells = make_cells(args)
    configs = [cell_config(args, c) for c in cells]
    rows = args.seeds * len(grid_points(grid_of(args)))  # grid points x seeds
    for cell, config in zip(cells, configs, strict=True):
        if cell[0] == "gym":  # a Box action space, bounded: checked before --out exists
            env_spec(config.env, config.max_episode_steps)
    if any(c[0] == "brax" for c in cells):
        from cimppo_jax.brax import mesh as parallel

        num_devices = parallel.make_mesh(args.devices).size
        for cell, config in zip(cells, configs, strict=True):
            if cell[0] == "brax":
                parallel.check_divides(args.placement, rows, config.num_envs, num_devices)
                build_brax_envs(config)
    records = [cell_record(args, c, cfg) for c, cfg in zip(cells, configs, strict=True)]
    return cells, configs, json.loads(json.dumps(records))


def build_brax_envs(config) -> None:
    """Builds (and caches, for the run) the training and evaluation envs of ``config``; a
    failure is one ``ValueError`` line, raised before ``--out`` exists."""
    from cimppo_jax.brax.trainer import env_args, make_env, make_eval_env

    for make in (make_env, make_eval_env):
        try:
            make(*env_args(config))
        except Exception as e:  # whatever Brax or MuJoCo raise: named, with the versions
            v = compat.versions()
            raise ValueError(
                f"cannot build Brax env {config.env!r} on backend {config.backend!r} "
                f"(brax {v['brax']}, mujoco {v['mujoco']}, mujoco-mjx {v['mujoco-mjx']}): "
                f"{type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}"
            ) from None


def comparable_args(args) -> dict:
    return {k: v for k, v in sorted(vars(args).items()) if k not in RUN_ONLY_FLAGS + ("out",)}


def _resume_diff(saved: dict, args, records, configs) -> list[str]:
    """How this sweep differs from the recorded one (``[]``: it may resume)."""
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
    now = json.loads(json.dumps(comparable_args(args)))
    for name, _, path in hyperparam_flags():
        if now.get(name) is None and old.get(name) is not None:
            values = {_get_at(cfg, (*path, name)) for cfg in configs}
            if len(values) == 1:
                now[name] = values.pop()
    return [
        f"{k}: was {old.get(k)!r}, now {now.get(k)!r}"
        for k in sorted(now.keys() | old.keys())
        if old.get(k) != now.get(k)
    ]


def prepare_out_dir(args, records, configs) -> str:
    """Creates ``--out`` and its ``config.json`` (never reusing a non-empty one unless
    resuming the same sweep: the same runs with the same resolved configs)."""
    out = args.out or os.path.join(
        "runs", "sweep-" + datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    )
    cfg_path = os.path.join(out, "config.json")
    saved = None
    if os.path.isdir(out) and os.listdir(out):
        if not args.resume:
            raise FileExistsError(
                f"output directory {out!r} exists and is not empty; pass --resume to continue "
                "that sweep, or choose another --out"
            )
        if os.path.exists(cfg_path):
            saved = analysis.load_record(out)
            diff = _resume_diff(saved, args, records, configs)
            if diff:
                raise ValueError(
                    f"--resume with different settings than {cfg_path}: " + "; ".join(diff)
                )
    elif args.resume:
        raise FileNotFoundError(f"--resume: nothing to resume in {out!r}")
    os.makedirs(out, exist_ok=True)
    if saved is None:
        record = {
            "args": comparable_args(args),
            "command": "python -m experiments.sweep " + " ".join(args.argv),
            "versions": compat.versions(),
            "created": datetime.datetime.now().isoformat(timespec="seconds"),
            "cells": records,
        }
        grid = grid_of(args)
        if grid:
            record["grid"] = {"axes": grid, "points": grid_points(grid)}
        analysis.write_json(cfg_path, record)
    elif "cells" not in saved:  # an older record: add what runs, keep everything it held
        analysis.write_json(cfg_path, {**saved, "cells": records})
        print(f"{cfg_path}: recorded the resolved config of every run")
    return out


def track_of(args, cell) -> dict:
    """The W&B run of a cell: project ``--track``, named after the cell."""
    return {"project": args.track, "name": cell_name(cell)}


def run_cell(args, cell, config, out_dir):
    """Trains one cell's seeds (Brax: fused; Gymnasium: host adapter) into ``out_dir``."""
    kind, env, penalty, kernel = cell
    common = dict(
        grid=grid_of(args) or None,
        out_dir=out_dir,
        resume=args.resume,
        ids={"env": env, "penalty": penalty, "kernel": kernel},
        options=run_options(args, config.num_updates),
        # Built per run: the loop closes its loggers when the run ends.
        loggers=default_loggers(out_dir, track=track_of(args, cell)) if args.track else None,
    )
    if kind == "brax":
        from cimppo_jax.brax.runner import run_brax

        return run_brax(
            config, seeds_of(args), devices=args.devices, placement=args.placement, **common
        )
    from cimppo_jax.gym.runner import run_gym

    video = None
    if args.video:
        os.makedirs(os.path.join(out_dir, "videos"), exist_ok=True)
        video = os.path.join(out_dir, "videos", f"{cell_name(cell)}.gif")
    return run_gym(config, seeds_of(args), video_path=video, **common)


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


def main(argv=None):
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv
    if not argv and args.total_steps is None:
        args.total_steps = 500_000
    try:
        cells, configs, records = plan(args)
        out_dir = prepare_out_dir(args, records, configs)
    except (ValueError, OSError, compat.IncompatibleVersionsError) as e:
        parser.error(str(e))  # OSError: FileExistsError, an unwritable --out, ...
    points = len(grid_points(grid_of(args)))
    grid = f" x {points} grid points" if points > 1 else ""
    print(f"sweep: {len(cells)} runs x {args.seeds} seeds{grid} -> {out_dir}")
    try:
        for cell, config in zip(cells, configs, strict=True):
            run_cell(args, cell, config, out_dir)
    except KeyboardInterrupt:
        print(f"stopped; continue with: {resume_command(argv, out_dir)}")
        analysis.summarize(out_dir, cells, swept=list(grid_of(args)))
        return 130
    summary, comparisons = analysis.summarize(out_dir, cells, swept=list(grid_of(args)))
    print("\n" + analysis.format_table(summary, comparisons))
    print(f"\nresults in {out_dir}/ (metrics.csv, summary.json, curves.png)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
