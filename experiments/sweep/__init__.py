"""Sweeps over tasks, penalties, kernels and seeds; results files, plots and a summary.

Examples::

    python -m experiments.sweep                      # a few-minute default, on Brax
    python -m experiments.sweep --env inverted_pendulum --penalty cim --kernel gaussian --seeds 4
    python -m experiments.sweep --env paper --penalty all --preset tuned --seeds 5
    python -m experiments.sweep --env Pendulum-v1 --penalty cim --alpha 0.5 --actor-lr 3e-4
    python -m experiments.sweep --env inverted_pendulum --penalty cim --alpha 0.1 1 10 --seeds 3
    python -m experiments.sweep --env BipedalWalker-v3 --backend envpool --penalty all --seeds 5

Brax tasks run on the fused trainer (seeds vmapped in one program); Gymnasium Box2D tasks
run on the host adapter (seeds stepped together, the update vmapped over them), or, with
``--backend envpool``, fused on envpool's C++ ports (rollout, GAE and update in one program). Every
traced hyper-parameter of :class:`~cimppo_jax.ppo.config.Hyperparams` and
:class:`~cimppo_jax.PenaltyConfig` has a flag (``--actor-lr``, ``--alpha``, ...; default:
the preset's value), generated from the fields, for both backends.

A hyper-parameter flag given several values (``--alpha 0.1 1 10``, ``--epsilon 0.1 0.2``)
sweeps them: the Cartesian product of all such flags is a grid
(:mod:`cimppo_jax.ppo.grid`) that every run trains in one program, each grid point x seed
a row, with a ``metrics.csv`` column per swept field; the tables, comparisons and curves
have one entry per point. Every value is validated before ``--out`` is created.

``--config DIR`` reruns a recorded sweep with flags on top; the static PPO settings
(``--num-epochs``, ``--max-grad-norm``, ``--anneal-lr``, ``--normalize-advantages``,
``--actor-widths``, ``--max-episode-steps``, ...) have one flag each, generated from
:class:`~cimppo_jax.ppo.config.PPOConfig` and its network. Scripts build a
:class:`~cimppo_jax.sweep.spec.SweepSpec` and call :func:`run_sweep`, never an argv.

Modules: ``spec`` (SweepSpec, Cell, the generated flags), ``plan`` (cells and their
validated configs), ``run`` (the output directory, training, resuming), ``cli``.

Output in ``--out``: ``config.json`` (the arguments and the resolved config of every run,
which :mod:`experiments.evaluate` rebuilds the runs from), ``metrics.csv`` (+
``metrics.jsonl``), ``summary.json``, ``curves.png`` (+ ``curves_episodes.png`` for the
Gymnasium tasks), ``checkpoints/`` for ``--resume`` and, with ``--video``, ``videos/``.
Every run's config is built (validated) before ``--out`` is created.
"""

from cimppo_jax.sweep.plan import (
    DEFAULT_BRAX_KERNEL,
    cell_config,
    cell_record,
    cim_label,
    expand_envs,
    expand_penalties,
    grid_of,
    make_cells,
    penalty_of,
    plan,
    records_of,
    resize,
    run_options,
    seeds_of,
    trainer_of,
)
from cimppo_jax.sweep.runner import prepare_out_dir, resume_command, run_cell, track_of
from cimppo_jax.sweep.spec import (
    RUN_ONLY,
    STATIC,
    TRACED,
    Cell,
    SweepSpec,
    flag_name,
    hyperparam_flags,
    static_flags,
)
from experiments.sweep.cli import build_parser, main, parse_spec, run_sweep

__all__ = [
    "DEFAULT_BRAX_KERNEL",
    "RUN_ONLY",
    "STATIC",
    "TRACED",
    "Cell",
    "SweepSpec",
    "build_parser",
    "cell_config",
    "cell_record",
    "cim_label",
    "expand_envs",
    "expand_penalties",
    "flag_name",
    "grid_of",
    "hyperparam_flags",
    "main",
    "make_cells",
    "parse_spec",
    "penalty_of",
    "plan",
    "prepare_out_dir",
    "records_of",
    "resize",
    "resume_command",
    "run_cell",
    "run_options",
    "run_sweep",
    "seeds_of",
    "static_flags",
    "track_of",
    "trainer_of",
]
