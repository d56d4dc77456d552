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
``--grid ENTRY=V1,V2,...`` gives an entry other points; every entry keeps the same count.
``--reuse-grid ENTRY=DIR`` takes the points an earlier comparison with the same settings
finished (:mod:`experiments.fair.reuse`); ``--seed-batch N`` runs the fresh and transfer
seeds N at a time, each batch a committable run of its own; ``--keep-rows DIR`` copies each
finished run's rows to ``DIR`` and continues an empty ``--out`` from them
(:mod:`experiments.fair.keep`).

Entries (:data:`ENTRIES`: the run labels of :mod:`cimppo_jax.penalties.labels` that are
entries, each tuned on its penalty's ``Penalty.tuning``): ``clip`` (epsilon), ``kl`` (the
KL target ``d_targ``), ``cim_paper`` and ``cim_authors`` (alpha; the CIM variants of
:mod:`cimppo_jax.penalties.cim`: ``cim_authors`` is the authors' literal CIM-1, tuned on
alpha 0.1 to 1000) and ``cim_adaptive`` (its target).
``--backend envpool`` runs a Gymnasium task fused on envpool.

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

Output in ``--out`` (default ``runs/fair-<task>``): ``config.json`` (the task, trainer and
seeds, and every entry's grid-stage Run record, :mod:`experiments.fair.record`),
``grid/<entry>/``, ``fresh/<entry>/``, ``transfer/<source task>/<entry>/`` (each a run
directory: ``metrics.csv``, ``checkpoints/``), ``picks.json``, ``transfer_picks.json``, and
the report (:func:`write_report`): ``report.md``, ``report.json``,
``plots/sensitivity.png``, ``plots/fresh_curves.png``. ``--report-only`` rebuilds the
report from those files.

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

Stalls: a run that makes no progress (a hang in XLA, see :mod:`cimppo_jax.runs.watchdog`;
``--stall-timeout``, ``--stall-factor``) ends the command with exit status 75
(:data:`~cimppo_jax.runs.watchdog.STALL_EXIT_CODE`) and every thread's stack in
``<run dir>/stall-<time>.txt``. The same command resumes it from its last checkpoint; its
stage line says that it ``stalled before`` and, when it finishes, ``resumed after`` the
stalls.
"""

from __future__ import annotations

from experiments.fair.cli import build_parser, main, run
from experiments.fair.markdown import report_markdown
from experiments.fair.plan import (
    ALPHA_GRID,
    DEFAULT_FRESH_SEEDS,
    DEFAULT_GRID_SEEDS,
    DEFAULT_STEPS,
    ENTRIES,
    EVALS_PER_RUN,
    GRIDS,
    NOT_COMPARED,
    STAGES,
    TRANSFER_POINTS,
    Entry,
    Plan,
    entry_run,
    make_plan,
    parse_grids,
    parse_seeds,
    prepare_out,
    run_options,
)
from experiments.fair.plots import RETURN_RANGE, write_plots
from experiments.fair.report import build_report, run_rate, stage_rate, versus_clip, write_report
from experiments.fair.rows import (
    DIVERGED_FILE,
    SPLIT_FILE,
    diverged_points,
    is_split,
    point_dir,
    point_of,
    run_complete,
    runs_of,
    stage_rows,
)
from experiments.fair.score import (
    eval_auc,
    grid_scores,
    point_stats,
    rank,
    transfer_picks,
    write_picks,
    write_transfer_picks,
)
from experiments.fair.stages import run_stage
from experiments.fair.verdicts import transfer_verdict, tuning_verdict, verdict

__all__ = [
    "build_parser",
    "run",
    "main",
    "report_markdown",
    "ENTRIES",
    "ALPHA_GRID",
    "GRIDS",
    "DEFAULT_STEPS",
    "STAGES",
    "DEFAULT_GRID_SEEDS",
    "DEFAULT_FRESH_SEEDS",
    "EVALS_PER_RUN",
    "TRANSFER_POINTS",
    "NOT_COMPARED",
    "parse_grids",
    "parse_seeds",
    "Entry",
    "Plan",
    "entry_run",
    "run_options",
    "make_plan",
    "prepare_out",
    "RETURN_RANGE",
    "write_plots",
    "run_rate",
    "stage_rate",
    "versus_clip",
    "build_report",
    "write_report",
    "SPLIT_FILE",
    "DIVERGED_FILE",
    "point_of",
    "point_dir",
    "is_split",
    "runs_of",
    "stage_rows",
    "diverged_points",
    "run_complete",
    "eval_auc",
    "point_stats",
    "rank",
    "grid_scores",
    "write_picks",
    "transfer_picks",
    "write_transfer_picks",
    "run_stage",
    "verdict",
    "transfer_verdict",
    "tuning_verdict",
]
