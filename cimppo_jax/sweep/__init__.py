"""A sweep's planner, installed with the library: a :class:`SweepSpec` (what a command line
or a script asks for) resolved once into :class:`Run` values (:func:`plan`), each a trainer,
task, label, kernel, validated config, seeds, grid and options, and ``config.json``'s record
of each (:meth:`Run.record`, :meth:`Run.from_record`).

``python -m experiments.sweep`` is the command line around it (its flags, output directory
and training loop); a script plans and trains the same runs::

    from cimppo_jax.sweep import SweepSpec, plan
    from cimppo_jax.trainers import get_trainer

    for run in plan(SweepSpec(env=["inverted_pendulum"], penalty=["cim"], seeds=2)):
        get_trainer(run.kind).run(run.config, list(run.seeds), **run.program_args(),
                                  ids=run.ids, options=run.options, out_dir="runs/x")
"""

from cimppo_jax._lazy import lazy_exports

_EXPORTS = {
    "Run": "cimppo_jax.sweep.run",
    "Cell": "cimppo_jax.sweep.spec",
    "SweepSpec": "cimppo_jax.sweep.spec",
    "cell_config": "cimppo_jax.sweep.plan",
    "make_cells": "cimppo_jax.sweep.plan",
    "plan": "cimppo_jax.sweep.plan",
    "records_of": "cimppo_jax.sweep.plan",
    "run_sweep": "cimppo_jax.sweep.runner",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
