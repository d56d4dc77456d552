"""Results of training runs: statistics over seeds, the penalty comparison, summaries, plots.

Reads what the runners write (``metrics.csv``, ``config.json``); needs no training and no
environment registry, so it also works on results copied from another machine::

    from cimppo_jax import analysis

    rows = analysis.read_rows("runs/paper")
    finals = analysis.final_returns(rows)  # {(env, penalty, kernel): per-seed final returns}
    comp = analysis.compare_penalties(
        {pen: f["eval"] for (env, pen, _), f in finals.items() if env == "Pendulum-v1"}
    )
    print(analysis.describe_comparison("Pendulum-v1", comp))

- :mod:`~cimppo_jax.analysis.stats`: Student-t, paired-t and Welch-t intervals (why not
  the bootstrap: its docstring), the comparison of the penalties of one task against the
  paper's claim CIM >= Clip > KL (Section V, Fig. 5): decided, not decided, or a tie.
- :mod:`~cimppo_jax.analysis.aggregate`: the claim across tasks (rliable's IQM of
  normalised scores and probability of improvement, stratified-bootstrap intervals).
- :mod:`~cimppo_jax.analysis.results`: rows, final returns, the common evaluated budget,
  ``summary.json``, the table (no t interval under 3 seeds or wider than the task's return
  range), merging split runs.
- :mod:`~cimppo_jax.analysis.plots`: mean and 95% band over seeds (clipped to the seeds'
  range; each seed below 5), the evaluation return beside the training return.
"""

from cimppo_jax.analysis.aggregate import (
    TASK_BOUNDS,
    aggregate_claim,
    describe_claim,
    normalise,
    probability_of_improvement,
    task_bounds,
)
from cimppo_jax.analysis.plots import (
    COLORS,
    MIN_BAND_SEEDS,
    band,
    curves_figure,
    draw_curves,
    episode_plots,
    eval_curves,
    grid_curves,
    plot_curves,
    plot_grid_curves,
    seed_curves,
)
from cimppo_jax.analysis.results import (
    PENALTY_ORDER,
    common_eval_step,
    compare_tasks,
    final_return_cell,
    final_returns,
    format_table,
    load_json,
    load_record,
    merge_runs,
    read_rows,
    strict_json,
    summarize,
    write_json,
)
from cimppo_jax.analysis.stats import (
    PAPER_ORDER,
    TIE_TOLERANCE,
    bootstrap_ci,
    bootstrap_diff_ci,
    compare_penalties,
    describe_comparison,
    difference,
    holm_comparisons,
    mean_ci95,
    paired_interval,
    t_interval,
    welch_interval,
)

__all__ = [
    "COLORS",
    "MIN_BAND_SEEDS",
    "PAPER_ORDER",
    "PENALTY_ORDER",
    "TASK_BOUNDS",
    "TIE_TOLERANCE",
    "aggregate_claim",
    "band",
    "curves_figure",
    "bootstrap_ci",
    "bootstrap_diff_ci",
    "common_eval_step",
    "compare_penalties",
    "holm_comparisons",
    "compare_tasks",
    "describe_claim",
    "describe_comparison",
    "difference",
    "draw_curves",
    "episode_plots",
    "eval_curves",
    "final_return_cell",
    "final_returns",
    "format_table",
    "grid_curves",
    "load_json",
    "load_record",
    "mean_ci95",
    "merge_runs",
    "normalise",
    "paired_interval",
    "plot_curves",
    "plot_grid_curves",
    "probability_of_improvement",
    "read_rows",
    "seed_curves",
    "strict_json",
    "summarize",
    "t_interval",
    "task_bounds",
    "welch_interval",
    "write_json",
]
