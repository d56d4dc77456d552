"""Dashboards: TensorBoard and Weights & Biases loggers (the protocol of
:mod:`cimppo_jax.runs.loggers`: ``write(rows)``, ``truncate(ids, after_update)``, ``close()``).

Both keep one dashboard run per *row* of a run: a seed and, in a grid, a grid point (the
swept fields named in ``grid``, whose values every row carries as columns). Both record a
row's configuration: ``config`` is a dict shared by every row, or a function
``config(ids, seed, point) -> dict`` giving each row its own (a sweep puts the row's
resolved config there). Each row's record is ``{**ids, "seed": seed, **point, **config}``.
"""

from __future__ import annotations

import hashlib
import json
import os
import time

from cimppo_jax.runs.metrics import run_name, split_row, to_json


def _numeric(metrics: dict) -> dict:
    return {
        k: v for k, v in metrics.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
    }


def _point(metrics: dict, grid) -> dict:
    """The grid point of a row: its values of the swept fields ``grid``."""
    return {k: float(metrics[k]) for k in grid if metrics.get(k) is not None}


def row_label(seed, point: dict) -> str:
    """``seed<k>``, then ``,<field>=<value>`` per swept field: a row's dashboard name."""
    return "".join([f"seed{seed}", *(f",{k}={v:g}" for k, v in point.items())])


def _record(config, ids: dict, seed, point: dict) -> dict:
    own = config(dict(ids), int(seed), dict(point)) if callable(config) else config
    return to_json({**ids, "seed": int(seed), **point, **dict(own or {})})


def flatten(record: dict, prefix: str = "") -> dict:
    """``record`` with nested dicts as dotted keys; lists as JSON text (TensorBoard's
    hyper-parameters are numbers, strings or booleans)."""
    out = {}
    for k, v in record.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, (list, tuple)):
            out[key] = json.dumps(v)
        elif v is None:
            out[key] = "None"
        else:
            out[key] = v
    return out


class TensorBoardLogger:
    """Scalars for TensorBoard (needs ``tensorboardX``), against the update number.

    Each row of a run gets its own event directory, ``log_dir/<run>/<row>`` (``<row>`` is
    :func:`row_label`: ``seed<k>``, with a grid ``seed<k>,alpha=0.1``), so TensorBoard
    overlays the seeds of a run in one chart per metric. When a row's directory is
    created, its record (module docstring) goes in as hyper-parameters (the HParams tab:
    nested keys dotted, see :func:`flatten`; the row's metrics are its metric columns) and
    as the text ``config`` (JSON, the nesting kept). ``truncate`` makes the next writer of
    that run purge the events past ``after_update`` (TensorBoard's ``purge_step``); it
    cannot count them and returns 0.
    """

    def __init__(self, log_dir, config=None, grid=()):
        try:
            from tensorboardX import SummaryWriter
            from tensorboardX.summary import hparams
        except ImportError as e:
            raise ImportError(
                "TensorBoard logging needs tensorboardX: pip install 'cimppo-jax[tensorboard]'"
            ) from e
        self._writer_cls, self._hparams = SummaryWriter, hparams
        self.log_dir = os.fspath(log_dir)
        self.config, self.grid = config, tuple(grid)
        self._writers: dict = {}
        self._purge: dict = {}

    def _writer(self, ids: dict, seed, point: dict, metrics: dict):
        key = (run_name(ids), row_label(seed, point))
        if key not in self._writers:
            path = os.path.join(self.log_dir, *key)
            purge = self._purge.pop(key, None)
            fresh = purge is None and not os.path.isdir(path)
            # The name carries only the second: a nanosecond suffix keeps a writer opened
            # in the same second (a quick resume) from overwriting, and sorts after it.
            w = self._writer_cls(path, purge_step=purge, filename_suffix=f".{time.time_ns()}")
            if fresh:  # a resumed row's directory has its hyper-parameters already
                record = _record(self.config, ids, seed, point)
                for summary in self._hparams(flatten(record), _numeric(metrics)):
                    w.file_writer.add_summary(summary)
                w.add_text("config", "```\n" + json.dumps(record, indent=2) + "\n```", 0)
            self._writers[key] = w
        return self._writers[key]

    def write(self, rows) -> None:
        used = set()
        for row in rows:
            ids, seed, update, metrics = split_row(row)
            w = self._writer(ids, seed, _point(metrics, self.grid), metrics)
            used.add(w)
            for k, v in _numeric(metrics).items():
                w.add_scalar(k, v, int(update))
        for w in used:
            w.flush()

    def truncate(self, ids: dict, after_update: int) -> int:
        name = run_name(ids)
        for key in [k for k in self._writers if k[0] == name]:
            self._writers.pop(key).close()
        run_dir = os.path.join(self.log_dir, name)
        for row in os.listdir(run_dir) if os.path.isdir(run_dir) else []:
            self._purge[(name, row)] = after_update + 1
        return 0

    def close(self) -> None:
        for w in self._writers.values():
            w.close()
        self._writers.clear()


def wandb_run_id(base: str, ids: dict, seed, point: dict) -> str:
    """A W&B run id (24 hex digits) that depends only on ``base`` (a sweep gives its
    output directory), the run's name and the row: the same row gets it again on resume."""
    text = "\n".join([base, run_name(ids), row_label(seed, point)])
    return hashlib.sha256(text.encode()).hexdigest()[:24]


class WandbLogger:
    """Rows to Weights & Biases (needs ``wandb``): one W&B run per row of a run (a seed,
    and with a grid a grid point), logged at ``step=update``, grouped by the run.

    Each W&B run is named ``<name>_<row>`` (``name`` defaults to the run's name, ``<row>``
    is :func:`row_label`), is in the W&B group ``group`` (default: the run's name), and
    has the row's record as its config (module docstring). ``mode="offline"`` writes
    under ``dir`` only (``wandb sync`` uploads it later); ``mode=None`` leaves it to
    ``WANDB_MODE``.

    ``id_base``: when given, each W&B run's id is :func:`wandb_run_id` of it and the row,
    so the same row of the same run always has the same id; with ``resume=True`` the W&B
    run is resumed (``resume="allow"``: continued if it exists, else created). W&B history
    cannot be rewritten: ``truncate`` drops nothing, and rows of updates a resumed W&B run
    already holds (before its ``run.step``) are skipped; a resume replays those updates
    identically.
    """

    def __init__(
        self,
        project=None,
        name=None,
        mode=None,
        dir=None,
        config=None,
        *,
        entity=None,
        group=None,
        grid=(),
        id_base=None,
        resume=False,
        **init_kwargs,
    ):
        try:
            import wandb
        except ImportError as e:
            raise ImportError(
                "Weights & Biases logging needs wandb: pip install 'cimppo-jax[track]'"
            ) from e
        if mode not in (None, "online", "offline", "disabled"):
            raise ValueError(
                f"invalid wandb mode {mode!r}; valid choices are 'online', 'offline', 'disabled'"
            )
        self._wandb = wandb
        self.project, self.entity, self.name, self.group, self.mode = (
            project, entity, name, group, mode
        )  # fmt: skip
        self.dir = None if dir is None else os.fspath(dir)
        self.config, self.grid = config, tuple(grid)
        self.id_base, self.resume = id_base, bool(resume)
        self.init_kwargs = init_kwargs
        self.runs: dict = {}  # (run name, row label) -> the W&B run

    def _start(self, ids: dict, seed, point: dict):
        if self.dir is not None:
            os.makedirs(self.dir, exist_ok=True)
        extra = dict(self.init_kwargs)
        if self.id_base is not None:
            extra["id"] = wandb_run_id(self.id_base, ids, seed, point)
            if self.resume:
                extra["resume"] = "allow"
        return self._wandb.init(
            project=self.project,
            entity=self.entity,
            name=f"{self.name or run_name(ids)}_{row_label(seed, point)}",
            group=self.group or run_name(ids),
            mode=self.mode,
            dir=self.dir,
            config=_record(self.config, ids, seed, point),
            reinit="create_new",  # the rows' runs are open side by side
            **extra,
        )

    def write(self, rows) -> None:
        for row in rows:
            ids, seed, update, metrics = split_row(row)
            point = _point(metrics, self.grid)
            key = (run_name(ids), row_label(seed, point))
            if key not in self.runs:
                self.runs[key] = self._start(ids, seed, point)
            run = self.runs[key]
            if int(update) >= run.step:  # a resumed W&B run already holds the earlier ones
                run.log(_numeric(metrics), step=int(update))

    def truncate(self, ids: dict, after_update: int) -> int:
        return 0

    def close(self) -> None:
        runs, self.runs = list(self.runs.values()), {}
        for run in runs:
            run.finish()
