"""The comparison's ``config.json``: its task, trainer, seeds and one Run per entry.

Each entry is recorded as the :meth:`~cimppo_jax.sweep.run.Run.record` of its grid stage
(its grid the entry's swept field, its seeds the grid seeds): the same record a sweep
writes per cell, so a comparison's settings are serialised in one place. The fresh and
transfer stages run the same Run on other seeds and points (their picks, ``picks.json`` and
``transfer_picks.json``, depend on the grid's results and are not planned ahead).

``config.json`` files written before the Runs (one table per setting: ``grids``,
``configs``, ``num_updates``, ``steps_per_update``, ``options``) are read as the same record
by :func:`normalise`, so a comparison started then still resumes; a file of neither layout
is refused with one line.
"""

from __future__ import annotations

from cimppo_jax.sweep.run import Run

#: The current layout: ``{"layout": 2, ..., "runs": [Run.record(), ...]}``.
LAYOUT = 2
#: Settings shared by the entries (besides the runs).
SHARED = ("task", "kind", "entries", "grid_seeds", "fresh_seeds")
#: The earlier layout's tables, one value per entry.
_OLD_TABLES = ("grids", "configs", "num_updates", "steps_per_update", "options")
#: Recorded options the Run record leaves out (never changed what runs).
_NOT_IN_RUN_OPTIONS = ("tensorboard",)


def make_record(task: str, kind: str, grid_seeds, fresh_seeds, runs) -> dict:
    """The record of a comparison whose entries' grid-stage Runs are ``runs`` (in the
    protocol's order)."""
    return {
        "layout": LAYOUT,
        "task": task,
        "kind": kind,
        "entries": [r.penalty for r in runs],
        "grid_seeds": list(grid_seeds),
        "fresh_seeds": list(fresh_seeds),
        "runs": [r.record() for r in runs],
    }


def _upgrade(saved: dict) -> dict:
    # The earlier layout's tables as the Run records they describe.
    task, kind = saved["task"], saved["kind"]
    runs = []
    for name in saved["entries"]:
        config = saved["configs"][name]
        grid = saved["grids"][name]
        field, values = grid["field"], list(grid["values"])
        options = {k: v for k, v in saved["options"][name].items() if k not in _NOT_IN_RUN_OPTIONS}
        kernel = config["hparams"]["penalty"]["kernel"]
        runs.append(
            {
                "name": f"{task}_{name}_{kernel}",
                "kind": kind,
                "env": task,
                "penalty": name,
                "kernel": kernel,
                "seeds": list(saved["grid_seeds"]),
                "options": options,
                "config": config,
                "grid": {field: values},
                "grid_points": [{field: v} for v in values],
            }
        )
    rest = {k: v for k, v in saved.items() if k not in (*_OLD_TABLES, *SHARED)}
    return {"layout": LAYOUT, **{k: saved[k] for k in SHARED}, "runs": runs, **rest}


def normalise(saved: dict, path: str = "config.json") -> dict:
    """``saved`` (a comparison's ``config.json``) in the current layout; the earlier layout
    is converted, anything else is a ValueError naming ``path``."""
    if saved.get("layout") == LAYOUT and "runs" in saved:
        return saved
    if "layout" not in saved and all(k in saved for k in (*SHARED, *_OLD_TABLES)):
        return _upgrade(saved)
    raise ValueError(
        f"{path} is not a fair comparison's record (layout {saved.get('layout')!r}; "
        f"expected {LAYOUT} with 'runs', or the earlier tables {list(_OLD_TABLES)})"
    )


def run_record(record: dict, entry: str) -> dict:
    """Entry ``entry``'s Run record in ``record`` (current layout); KeyError if absent."""
    for r in record["runs"]:
        if r["penalty"] == entry:
            return r
    raise KeyError(f"the comparison has no entry {entry!r}; it has {record['entries']}")


def entry_run(record: dict, entry: str) -> Run:
    """Entry ``entry``'s grid-stage :class:`~cimppo_jax.sweep.run.Run`, rebuilt."""
    return Run.from_record(run_record(record, entry))


def swept(record: dict, entry: str) -> tuple[str, list]:
    """``(field, values)``: the one field entry ``entry`` tunes and its grid."""
    ((field, values),) = run_record(record, entry)["grid"].items()
    return field, list(values)
