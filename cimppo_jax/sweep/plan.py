"""Planning a sweep: its cells, each cell's validated config, and what ``config.json`` records.

Everything here reads a :class:`~cimppo_jax.sweep.spec.SweepSpec`; nothing is written.
"""

from __future__ import annotations

import dataclasses
import json

import jax

from cimppo_jax.brax.playground import PREFIX, canonical, check_name
from cimppo_jax.brax.trainer import brax_env_names, is_playground_env
from cimppo_jax.divergences.kernels import KERNELS
from cimppo_jax.gym.envs import PAPER_ALIAS, PAPER_TASKS, is_gym_env, paper_kernel
from cimppo_jax.gym.envs import expand_envs as expand_gym_envs
from cimppo_jax.penalties import PAPER_PENALTIES
from cimppo_jax.penalties.cim import DEFAULT_CIM_VARIANT
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.penalties.labels import label_of_variant, labels, named_penalty
from cimppo_jax.penalties.registry import get_penalty
from cimppo_jax.penalties.switch import is_switched, switched_name
from cimppo_jax.ppo.grid import grid_points, stack_hparams
from cimppo_jax.runs.configio import traced_fields
from cimppo_jax.runs.loggers import LOGGERS
from cimppo_jax.runs.loop import RunOptions
from cimppo_jax.sweep.run import Run
from cimppo_jax.sweep.spec import (
    TRACED,
    Cell,
    SweepSpec,
    flag_name,
    hyperparam_flags,
    static_flags,
)
from cimppo_jax.trainers import TRAINERS, PresetRequest, get_trainer, trainers_for
from cimppo_jax.validation import check_choice

#: The CIM kernel of a Brax env when --kernel names none: the smooth kernel of Table I with
#: the largest curvature at pi_old (15/8), whose squared CIM learned inverted_pendulum on every
#: seed at alpha 1 where the gaussian's and epanechnikov's oscillated (docs/RESULTS.md).
DEFAULT_BRAX_KERNEL = "biweight"


def expand_envs(names):
    """``[(kind, env)]`` with kind ``"brax"`` or ``"gym"``; unknown names raise ValueError.

    A MuJoCo Playground env is a ``"brax"`` task (the fused trainer), recorded by its
    registry name (:func:`cimppo_jax.brax.playground.canonical`); without the playground
    extra it raises the install command. A Gymnasium paper id is
    mapped to its current id with a one-line notice; ``"paper"`` is the paper's four tasks.
    """
    brax_names = brax_env_names()
    out = []
    for name in names:
        if name in brax_names:
            out.append(("brax", name))
        elif name == PAPER_ALIAS or is_gym_env(name):
            out.extend(("gym", g) for g in expand_gym_envs([name]))
        elif is_playground_env(name):
            check_name(name)  # an unknown name, or the extra missing: one line, said now
            out.append(("brax", canonical(name, brax_names)))
        else:
            raise ValueError(
                f"unknown env {name!r}; valid choices are Brax envs {brax_names}, "
                f"MuJoCo Playground envs ({PREFIX}<name>), "
                f"Gymnasium tasks {list(PAPER_TASKS)} or {PAPER_ALIAS!r}"
            )
    return list(dict.fromkeys(out))


def expand_penalties(names, cim_variant: str = DEFAULT_CIM_VARIANT):
    """The run labels of ``--penalty`` (:func:`cimppo_jax.penalties.labels.labels`), in order:
    ``all`` is the paper's three, and the default CIM form's label stands for ``cim_variant``'s
    (``--penalty cim --cim-variant authors`` runs ``cim_authors``)."""
    table = labels()
    if "all" in names:
        names = list(PAPER_PENALTIES)
    for n in names:
        if n not in table:
            raise ValueError(f"unknown penalty {n!r}; valid choices are {list(table)} or 'all'")
    default, chosen = label_of_variant(DEFAULT_CIM_VARIANT), label_of_variant(cim_variant)
    return list(dict.fromkeys(chosen if n == default else n for n in names))


def trainer_of(kind: str, env: str, backend: str) -> str:
    """The trainer of a task (``"brax"``, ``"gym"`` or ``"envpool"``) under ``--backend``:
    ``auto`` trains Brax envs fused and Gymnasium tasks on the host adapter; ``envpool``
    trains the Gymnasium tasks fused on envpool's ports."""
    check_choice("--backend", backend, ("auto", *TRAINERS))  # the live table
    valid = trainers_for(kind)  # the default first (:mod:`cimppo_jax.trainers`)
    if backend == "auto":
        return valid[0]
    if backend in valid:
        return backend
    raise ValueError(
        f"--backend {backend} cannot train {env!r} (a {kind} task); "
        f"valid choices for it are {['auto', *valid]}"
    )


def make_cells(spec: SweepSpec) -> list[Cell]:
    """The :class:`Cell` runs of the sweep (names checked, no config)."""
    envs = [(trainer_of(k, e, spec.backend), e) for k, e in expand_envs(spec.env)]
    no_video = sorted({k for k, _ in envs if not get_trainer(k).records_video})
    if spec.video and no_video:
        raise ValueError(f"--video: the {no_video[0]} trainer records no video; leave --video out")
    for name in spec.logger or ():
        check_choice("--logger", name, tuple(LOGGERS))
    penalties = expand_penalties(spec.penalty, spec.cim_variant)
    table = labels()
    for k in spec.kernel or []:
        if k not in KERNELS:
            raise ValueError(f"unknown kernel {k!r}; valid choices are {list(KERNELS)}")
    if spec.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {spec.seeds}")
    if spec.total_steps is not None and spec.total_steps < 1:
        raise ValueError(f"--total-steps must be >= 1, got {spec.total_steps}")
    cells = []
    for kind, env in envs:
        if spec.kernel:
            kernels = list(spec.kernel)
        else:  # a paper task's Table III kernel
            kernels = [paper_kernel(env) if is_gym_env(env) else DEFAULT_BRAX_KERNEL]
        for pen in penalties:
            # A CIM form runs once per kernel; the other penalties run once, labelled with
            # the first kernel so that every row of metrics.csv has one.
            if not table[pen].per_kernel:
                cells.append(Cell(kind, env, pen, kernels[0]))
                continue
            fixed = table[pen].fields.get("kernel")  # e.g. the authors' gaussian
            for kern in spec.kernel or ([fixed] if fixed else kernels):
                cells.append(Cell(kind, env, pen, kern))
    return cells


def cim_label(variant: str) -> str:
    """The penalty column of a CIM variant's runs: ``cim`` (the default form,
    :data:`~cimppo_jax.penalties.cim.DEFAULT_CIM_VARIANT`) or ``cim_<variant>``."""
    return label_of_variant(variant)


def penalty_of(spec: SweepSpec, penalty: str, kernel: str) -> PenaltyConfig:
    """The cell's penalty: its label's configuration (a CIM variant's fields, or a penalty's
    Table III constants); the explicit static flags (``--sigma-rule``, ``--estimator``,
    ``--squared``) applied on top."""
    config = named_penalty(penalty, kernel)
    changes = {"sigma_rule": spec.sigma_rule}
    if spec.estimator is not None:
        changes["estimator"] = spec.estimator
    if spec.squared is not None:
        changes["squared"] = spec.squared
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


def _with_static(config, static: dict):
    """``config`` with the static settings of ``static`` (``--num-epochs``, ...) set where
    :data:`~cimppo_jax.sweep.spec.STATIC` says they live; an invalid value names its flag."""
    for name, _, path, _ in static_flags():
        if name in static:
            value = None if static[name] == "none" else static[name]
            try:
                config = _replace_at(config, path, {name: value})
            except (ValueError, TypeError) as e:
                raise ValueError(f"{flag_name(name)} {static[name]!r}: {e}") from None
    return config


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


def cell_config(spec: SweepSpec, cell: Cell):
    """The validated config (``TrainConfig`` or ``GymTrainConfig``) of one sweep cell.

    The preset of the cell's trainer, then the same flags on either: the size rule of
    :func:`resize`, the static PPO settings given, the penalty's choices, and every
    hyper-parameter flag that was given.
    """
    kind, env, penalty, kernel = cell
    trainer = get_trainer(kind)
    request = PresetRequest(
        preset=spec.preset,
        total_steps=spec.total_steps,
        eval_episodes=spec.eval_episodes,
        num_eval_envs=spec.num_eval_envs,
        brax_backend=spec.brax_backend,
        env_block=spec.env_block,
        gym_vector=spec.gym_vector,
    )
    config = trainer.preset(env, penalty_of(spec, penalty, kernel), request)
    pen = config.hparams.penalty  # as the preset set it (Brax: its d_targ)
    config = resize(config, spec.num_envs, spec.unroll_length, spec.num_minibatches)
    if spec.total_steps is not None:  # of the resized updates, at least one
        steps = max(spec.total_steps, config.steps_per_update)
        config = dataclasses.replace(config, total_steps=steps)
    config = _with_static(config, spec.static)
    config = _replace_at(config, ("hparams",), {"penalty": pen})
    for cls, path in TRACED:
        given = {}
        for n in traced_fields(cls):
            values = spec.hparam_values(n)
            for v in values or ():  # each value on its own, so an error names it
                try:
                    _replace_at(config, path, {n: v})
                except ValueError as e:
                    raise ValueError(f"{flag_name(n)} {v:g}: {e}") from None
            if values is not None and len(values) == 1:
                given[n] = values[0]
        if given:
            config = _replace_at(config, path, given)
    grid = grid_of(spec)
    if grid:  # every point as a whole (each value is valid alone, as checked above)
        stack_hparams(config.hparams, grid_points(grid))
    return trainer.finish(config)  # envpool: the Gymnasium preset, fused


def grid_of(spec: SweepSpec) -> dict[str, list[float]]:
    """``{field: values}`` of the hyper-parameter flags given several values, in flag order:
    the grid every run of the sweep trains (``{}``: none). A value given twice is an error."""
    grid = {}
    for name, _, _ in hyperparam_flags():
        values = spec.hparam_values(name)
        if values is None or len(values) < 2:
            continue
        twice = sorted({v for v in values if values.count(v) > 1})
        if twice:
            raise ValueError(f"{flag_name(name)} lists {twice[0]:g} more than once")
        grid[name] = values
    return grid


def seeds_of(spec: SweepSpec) -> list[int]:
    return list(range(spec.seed_offset, spec.seed_offset + spec.seeds))


def run_options(spec: SweepSpec, num_updates: int) -> RunOptions:
    chunk = spec.chunk_updates or max(1, num_updates // 100)
    # An evaluation runs whole episodes without learning: about 5 per run keeps it cheap.
    every = spec.eval_every if spec.eval_every is not None else max(chunk, num_updates // 5)
    return RunOptions(
        chunk_updates=chunk,
        eval_every=every,
        progress=not spec.no_progress,
        tensorboard=spec.tensorboard,
        stall_timeout=spec.stall_timeout,
        stall_factor=spec.stall_factor,
        checkpoint_interval=spec.checkpoint_interval,
    )


def run_of(spec: SweepSpec, cell: Cell, config) -> Run:
    """The resolved :class:`~cimppo_jax.sweep.run.Run` of one cell of ``config``."""
    return Run(
        *cell,
        config=config,
        seeds=seeds_of(spec),
        options=run_options(spec, config.num_updates),
        grid=grid_of(spec),
        devices=spec.devices,
        placement=spec.placement,
    )


def cell_record(spec: SweepSpec, cell: Cell, config) -> dict:
    """What ``config.json`` holds of one run (:meth:`~cimppo_jax.sweep.run.Run.record`)."""
    return run_of(spec, cell, config).record()


def share_programs(cells, configs) -> list:
    """``configs`` with the penalties of each task, on a trainer that shares compiled
    programs between runs of equal static settings, made members of one switched penalty
    (:mod:`cimppo_jax.penalties.switch`): their runs then compile one program, not one each.

    A task's cells are switched only when their penalties are distinct and can be one
    switched penalty, and their static penalty fields differ only where the members that
    read the field (``Penalty.fields``) agree: their value is taken, so every member
    trains what it trained alone. The ``cim`` diagnostic every run logs then uses the
    switched config's kernel and form (for Clip and KL in the main job, the squared CIM of
    the CIM run). Otherwise, or when the rest of the configs differ in a static setting,
    the task's configs are returned unchanged.
    """
    groups: dict[tuple, list[int]] = {}
    for i, cell in enumerate(cells):
        if get_trainer(cell.kind).shares_programs:
            groups.setdefault((cell.kind, cell.env), []).append(i)
    out = list(configs)
    static = [
        f.name
        for f in dataclasses.fields(PenaltyConfig)
        if not f.metadata.get("pytree_node", True) and f.name != "penalty"
    ]
    for rows in groups.values():
        pens = [configs[i].hparams.penalty for i in rows]
        names = [p.penalty for p in pens]
        if len(rows) < 2 or len(set(names)) != len(names) or any(map(is_switched, names)):
            continue
        name = switched_name(names)
        try:
            get_penalty(name)  # e.g. two members adapting on different statistics
        except ValueError:
            continue
        merged = _merged_static(pens, static)
        if merged is None:
            continue
        switched = [
            _replace_at(
                configs[i], ("hparams", "penalty"), dict(merged, penalty=name, member=float(k))
            )
            for k, i in enumerate(rows)
        ]
        if len({jax.tree.structure(c) for c in switched}) == 1:  # one program between them
            for i, config in zip(rows, switched, strict=True):
                out[i] = config
    return out


def _merged_static(pens, static) -> dict | None:
    # The static fields of the switched config, or None where the members need different
    # values (two that read the field differ, or none reads it and the cells differ).
    merged = {}
    for f in static:
        values = {getattr(p, f) for p in pens}
        read = {getattr(p, f) for p in pens if f in get_penalty(p.penalty).fields}
        if len(values) == 1 or len(read) == 1:
            merged[f] = (values if len(values) == 1 else read).pop()
        else:
            return None
    return merged


def plan(spec: SweepSpec) -> list[Run]:
    """The sweep's runs, resolved once: every config built (validated), the programs shared
    where they can be, every trainer's pre-flight check passed (before ``--out`` exists)."""
    cells = make_cells(spec)
    configs = [cell_config(spec, c) for c in cells]
    if not spec.separate_programs:
        configs = share_programs(cells, configs)
    runs = [run_of(spec, c, cfg) for c, cfg in zip(cells, configs, strict=True)]
    for run in runs:
        rows = len(run.seeds) * len(run.points)  # grid points x seeds
        get_trainer(run.kind).preflight(run.config, rows, run.devices, run.placement)
    return runs


def records_of(runs) -> list[dict]:
    """``config.json``'s ``cells``: each run's record, as JSON reads it back."""
    return json.loads(json.dumps([r.record() for r in runs]))
