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

- :mod:`~cimppo_jax.analysis.stats`: t and bootstrap confidence intervals, the comparison
  of the penalties against the paper's claim CIM >= Clip > KL (Section V, Fig. 5).
- :mod:`~cimppo_jax.analysis.results`: rows, final returns, the common evaluated budget,
  ``summary.json``, merging split runs.
- :mod:`~cimppo_jax.analysis.plots`: mean and 95% band over seeds, one panel per task.
"""

from cimppo_jax.analysis.plots import (
    COLORS,
    draw_curves,
    episode_plots,
    grid_curves,
    plot_curves,
    plot_grid_curves,
    seed_curves,
)
from cimppo_jax.analysis.results import (
    PENALTY_ORDER,
    common_eval_step,
    compare_tasks,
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
    bootstrap_ci,
    bootstrap_diff_ci,
    compare_penalties,
    describe_comparison,
    mean_ci95,
)

__all__ = [
    "COLORS",
    "PAPER_ORDER",
    "PENALTY_ORDER",
    "bootstrap_ci",
    "bootstrap_diff_ci",
    "common_eval_step",
    "compare_penalties",
    "compare_tasks",
    "describe_comparison",
    "draw_curves",
    "episode_plots",
    "final_returns",
    "format_table",
    "grid_curves",
    "load_json",
    "load_record",
    "mean_ci95",
    "merge_runs",
    "plot_curves",
    "plot_grid_curves",
    "read_rows",
    "seed_curves",
    "strict_json",
    "summarize",
    "write_json",
]
