"""The chunked host loop shared by the Brax runner and the Gymnasium adapter's runner.

A :class:`~cimppo_jax.runs.backend.Backend` supplies the training (``advance``) and the
evaluation; :func:`run_loop` does the rest: progress bar, rows to the loggers, periodic
evaluation, checkpoints after every chunk (atomic), exact resume, Ctrl-C or SIGTERM
(checkpoint, then stop), the stop on a non-finite guarded metric or parameter, and the
stall watchdog (:mod:`cimppo_jax.runs.watchdog`: a phase that overruns ends the process
with :data:`~cimppo_jax.runs.watchdog.STALL_EXIT_CODE` and every thread's stack on disk).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time

import numpy as np
from tqdm.auto import tqdm

from cimppo_jax import compat
from cimppo_jax.policy import write_policies
from cimppo_jax.runs.backend import Backend
from cimppo_jax.runs.checkpoint import Checkpointer
from cimppo_jax.runs.configio import dict_diff
from cimppo_jax.runs.frozen import FrozenPolicyNotice
from cimppo_jax.runs.guard import check_finite
from cimppo_jax.runs.loggers import Logger, TensorBoardLogger, default_loggers
from cimppo_jax.runs.metrics import ROW_KEYS, rows_from_chunk, run_name, to_json
from cimppo_jax.runs.signals import Signals
from cimppo_jax.runs.watchdog import (
    DEFAULT_STALL_FACTOR,
    DEFAULT_STALL_TIMEOUT,
    Rates,
    Watchdog,
    allowed_seconds,
    check_stall_options,
    injected_stall,
)


def check_checkpoint_interval(seconds) -> None:
    """Raises a one-line ``ValueError`` unless ``seconds`` is a finite number >= 0."""
    if (
        isinstance(seconds, bool)
        or not isinstance(seconds, (int, float))
        or not 0 <= seconds < float("inf")
    ):
        raise ValueError(f"checkpoint interval must be seconds (a number >= 0), got {seconds!r}")


#: The :class:`RunOptions` fields that change how a run is shown, watched or saved, never
#: what it computes: a recorded run does not keep them, so a resume may change them.
UNRECORDED_OPTIONS = (
    "progress", "write_policies", "stall_timeout", "stall_factor", "checkpoint_interval",
)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """How a run is driven from the host.

    Attributes:
      chunk_updates: updates per compiled call; also the logging and checkpoint grain.
        Resuming needs the same value (the compiled chunks must be the same programs).
      eval_every: deterministic evaluation every this many updates (rounded up to whole
        chunks); 0 evaluates only at the end.
      checkpoint_every: checkpoint every this many chunks (and always at the end).
      checkpoint_interval: seconds of wall time that must have passed since the last
        checkpoint (or the start) before another is taken at a ``checkpoint_every`` chunk;
        the end of the run, ``stop_after`` and a signal always checkpoint. A save of a
        Brax state takes a few tenths of a second, so short chunks would otherwise spend
        more time saving than training; a hard kill loses at most this long plus a chunk.
        0: no time condition. Ignored in a multi-process run (its saves are collective).
      stop_after: stop (with a checkpoint) after this many updates in total; None runs on.
      progress: show a progress bar.
      write_policies: at the end, write each row's policy (``out_dir/policies/``, see
        :mod:`cimppo_jax.policy`) when the backend has a ``policy_spec()``.
      tensorboard: also log to TensorBoard (needs tensorboardX): adds a
        :class:`~cimppo_jax.runs.loggers.TensorBoardLogger` on ``out_dir/tensorboard``
        (a directory per seed and grid point, the backend's ``meta``, its resolved config,
        as hyper-parameters) unless the loggers already hold one.
      stall_timeout: the watchdog's floor, seconds: what the start (init, restore), a
        chunk that compiles (the first of its length) and a checkpoint may take before the
        run is declared stalled (see :mod:`cimppo_jax.runs.watchdog`); ``None``: no
        watchdog.
      stall_factor: a chunk or evaluation with a measured rate may take this many times
        its expected time (at least ``watchdog.STALL_MIN_SECONDS``, or the floor if lower).
    """

    chunk_updates: int = 10
    eval_every: int = 0
    checkpoint_every: int = 1
    checkpoint_interval: float = 0.0
    stop_after: int | None = None
    progress: bool = True
    tensorboard: bool = False
    write_policies: bool = True
    stall_timeout: float | None = DEFAULT_STALL_TIMEOUT
    stall_factor: float = DEFAULT_STALL_FACTOR

    def __post_init__(self):
        for name in ("chunk_updates", "checkpoint_every"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if not isinstance(self.eval_every, int) or self.eval_every < 0:
            raise ValueError(f"eval_every must be an int >= 0, got {self.eval_every!r}")
        check_checkpoint_interval(self.checkpoint_interval)
        if self.stop_after is not None and (
            not isinstance(self.stop_after, int) or self.stop_after < 1
        ):
            raise ValueError(f"stop_after must be a positive int or None, got {self.stop_after!r}")
        check_stall_options(self.stall_timeout, self.stall_factor)


@dataclasses.dataclass
class RunResult:
    """What a finished (or stopped) run leaves: its final state and the rows it logged."""

    state: object
    rows: list
    updates_done: int
    num_updates: int
    final_eval: dict | None
    checkpoint_dir: str

    @property
    def complete(self) -> bool:
        return self.updates_done >= self.num_updates


def _check_backend(backend) -> None:
    if not isinstance(backend, Backend):
        missing = [
            n
            for n in (
                "init_state",
                "advance",
                "evaluate",
                "params_of",
                "policy_spec",
                "close",
                "num_updates",
                "steps_per_update",
                "seeds",
                "ids",
                "meta",
                "guarded_metrics",
                "progress_metric",
                "writes_logs",
                "grid_columns",
                "frozen_hint",
            )
            if not hasattr(backend, n)
        ]
        raise ValueError(
            f"backend {type(backend).__name__} lacks {missing} of the Backend protocol"
        )
    clash = [k for k in backend.ids if k in ROW_KEYS]
    if clash:
        raise ValueError(f"backend ids {list(backend.ids)} use reserved column names {clash}")
    if not backend.seeds:
        raise ValueError("backend has no seeds; need at least one")


def run_loop(
    backend: Backend,
    *,
    out_dir,
    resume: bool = False,
    options: RunOptions | None = None,
    loggers=None,
) -> RunResult:
    """Trains ``backend`` in chunks; see the module docstring.

    Args:
      backend: the :class:`~cimppo_jax.runs.backend.Backend`; closed when the loop ends.
      out_dir: run directory; checkpoints go to ``out_dir/checkpoints/<run>``, ``<run>``
        being the backend's ``ids`` values joined by ``_``.
      resume: continue from the latest checkpoint (the newest readable one, if the
        latest is damaged: see :meth:`~cimppo_jax.runs.checkpoint.Checkpointer.restore`),
        dropping the logged rows past it; with no checkpoint yet, start over, dropping
        the run's rows. Without it an existing checkpoint of the same run is an error
        (nothing is overwritten silently).
      options: :class:`RunOptions`.
      loggers: where rows go (see :mod:`cimppo_jax.runs.loggers`); ``None`` means
        :func:`~cimppo_jax.runs.loggers.default_loggers` of ``out_dir``, ``[]`` none.
        They are closed when the loop ends (build new ones for the next run).

    Raises:
      KeyboardInterrupt: on Ctrl-C or SIGTERM (message ``"signal <n>"``), once the
        checkpoint of the last complete chunk is on disk; a command line should exit with
        its own status for it (``experiments.sweep`` returns 130).
      NonFiniteError: on a non-finite guarded metric or parameter.
    """
    _check_backend(backend)
    options = options or RunOptions()
    signals = Signals()
    given, loggers = loggers, []
    try:
        out_dir = os.fspath(out_dir)
        writes = backend.writes_logs
        if not writes:
            given = []  # another process of a multi-process job writes them
        # The dashboards' rows: one per seed and grid point, each with the run's config.
        grid = list(backend.grid_columns)
        config = dict(backend.meta)
        if given is None:
            loggers = default_loggers(
                out_dir, tensorboard=options.tensorboard, config=config, grid=grid
            )
        else:
            given = list(given)
            bad = [g for g in given if not isinstance(g, Logger)]
            if bad:
                raise ValueError(f"loggers need write, truncate and close; got {bad}")
            loggers = given
        tensorboard = options.tensorboard and writes
        if tensorboard and not any(isinstance(g, TensorBoardLogger) for g in loggers):
            tb_dir = os.path.join(out_dir, "tensorboard")
            loggers.append(TensorBoardLogger(tb_dir, config=config, grid=grid))
        return _run(backend, out_dir, resume, options, loggers, signals)
    finally:
        signals.uninstall()
        try:
            for g in loggers:
                g.close()
        finally:
            backend.close()


@dataclasses.dataclass(frozen=True)
class _Context:
    """What every step of one run reads: the backend, its checkpoints and rows' identity,
    the options, the loggers, signals and the watchdog's ``watch``."""

    backend: object
    ckpt: Checkpointer
    ids: dict
    seeds: list
    num_updates: int
    guarded: tuple
    name: str
    options: RunOptions
    loggers: list
    signals: Signals
    watch: object
    rates: Rates
    meta: dict
    versions: dict


def _run(backend, out_dir, resume, options, loggers, signals) -> RunResult:
    ids, seeds = dict(backend.ids), [int(s) for s in backend.seeds]
    name = run_name(ids)
    ckpt = Checkpointer(os.path.join(out_dir, "checkpoints", name))
    watchdog = None if options.stall_timeout is None else Watchdog(out_dir)
    try:
        watch, rates = _watcher(watchdog, options)
        ctx = _Context(
            backend=backend,
            ckpt=ckpt,
            ids=ids,
            seeds=seeds,
            num_updates=int(backend.num_updates),
            guarded=tuple(backend.guarded_metrics),
            name=name,
            options=options,
            loggers=loggers,
            signals=signals,
            watch=watch,
            rates=rates,
            meta=to_json(dict(backend.meta, chunk_updates=options.chunk_updates, seeds=seeds)),
            versions=compat.versions(),
        )
        on_disk = ckpt.latest_step()
        with watch("the start (init, restore)", None, on_disk):
            start_at = _start(ctx, resume, on_disk)
        result = _chunks(ctx, *start_at)
    finally:
        if watchdog is not None:
            watchdog.close()
        ckpt.close()
    if options.write_policies:
        _write_policies(backend, out_dir, name, ids, seeds, result)
    return result


def _write_policies(backend, out_dir, name, ids, seeds, result) -> None:
    # A backend that can describe its policy gets one policy file per row (cimppo_jax.policy).
    if result.updates_done == 0:
        return
    # Every process gathers (a sharded row axis makes it a collective); only the writer
    # asks for the spec: a backend may build it from its env, and in a multi-process job an
    # eager env step lands on jax.devices()[0], another process's device.
    params = backend.params_of(result.state)
    if not backend.writes_logs:
        return
    spec = backend.policy_spec()
    if spec is None:
        return
    write_policies(
        out_dir,
        name,
        spec,
        params,
        seeds,
        backend.grid_columns,
        {"ids": ids, "update": int(result.updates_done)},
    )


def _watcher(watchdog, options):
    """``watch(what, expected, resume_from)``: the watchdog armed for a block (or not)."""
    rates = Rates()

    def watch(what, expected, resume_from):
        if watchdog is None:
            return contextlib.nullcontext()
        limit = allowed_seconds(expected, options.stall_timeout, options.stall_factor)
        return watchdog.watch(what, limit, resume_from=resume_from)

    return watch, rates


def _start(ctx: _Context, resume, on_disk):
    """``(state, done, wall_offset, saved_step)``: fresh, or the checkpoint restored."""
    ckpt, ids, meta, loggers = ctx.ckpt, ctx.ids, ctx.meta, ctx.loggers
    init_state = ctx.backend.init_state()
    state, done, wall_offset, saved_step = init_state, 0, 0.0, None
    if on_disk is not None:
        if not resume:
            raise FileExistsError(
                f"{ckpt.directory} already holds a checkpoint of this run; pass resume=True "
                "(--resume) to continue it, or choose another output directory"
            )
        # The newest readable step (a damaged latest one is set aside, with a warning).
        saved_step, state, saved = ckpt.restore(init_state, set_aside=True)
        keys = ("chunk_updates", "seeds", *sorted(meta.keys() - {"chunk_updates", "seeds"}))
        diffs = dict_diff({k: saved.get(k) for k in keys}, {k: meta.get(k) for k in keys})
        if diffs:
            path, was, now = diffs[0]
            more = f" (and {len(diffs) - 1} more)" if len(diffs) > 1 else ""
            raise ValueError(
                f"cannot resume {ckpt.directory}: {path} was {was!r}, now {now!r}{more}"
            )
        done, wall_offset = int(saved["update"]), float(saved.get("wall_time") or 0.0)
        for g in loggers:  # rows past the step restored are replayed
            g.truncate(ids, done)
    elif resume:
        for g in loggers:  # stopped before its first checkpoint: it starts over
            g.truncate(ids, 0)
    return state, done, wall_offset, saved_step


class _Saver:
    """The run's checkpoints: each update saved at most once (orbax refuses an existing
    step), never cut short by a signal, watched by the watchdog."""

    def __init__(self, ctx: _Context, saved_step, start: float):
        self.ctx, self.saved_step, self.start = ctx, saved_step, start
        self.last = time.perf_counter()  # the run's start counts as a save: nothing to lose

    def due(self, chunk_index: int) -> bool:
        options = self.ctx.options
        # Processes whose clocks differ must still save the same steps together.
        interval = 0.0 if self.ctx.ckpt.collective else options.checkpoint_interval
        return (
            chunk_index % options.checkpoint_every == 0
            and time.perf_counter() - self.last >= interval
        )

    def __call__(self, update, state) -> None:
        ctx = self.ctx
        if update == self.saved_step:
            return
        with (
            ctx.watch(f"the checkpoint of update {update}", None, self.saved_step),
            ctx.signals.held(),  # a signal now is raised once the checkpoint is complete
        ):
            # versions: what wrote this step (a resume may run on others: not compared)
            wall = time.perf_counter() - self.start
            meta = dict(ctx.meta, update=update, wall_time=wall, versions=ctx.versions)
            ctx.ckpt.save(update, state, meta)
            self.saved_step, self.last = update, time.perf_counter()


def _chunks(ctx: _Context, state, done, wall_offset, saved_step) -> RunResult:
    backend, ckpt, ids, seeds = ctx.backend, ctx.ckpt, ctx.ids, ctx.seeds
    num_updates, guarded, options, signals = ctx.num_updates, ctx.guarded, ctx.options, ctx.signals
    watch, rates = ctx.watch, ctx.rates
    stop = num_updates if options.stop_after is None else min(num_updates, options.stop_after)
    rows: list = []
    final_eval = None
    bar = tqdm(
        total=num_updates,
        initial=done,
        disable=not options.progress,
        desc=ctx.name,
        unit="upd",
        dynamic_ncols=True,
    )
    start = time.perf_counter() - wall_offset
    save = _Saver(ctx, saved_step, start)
    chunk_index = 0

    signals.install()
    recent = float("nan")
    frozen = FrozenPolicyNotice(backend.frozen_hint)
    try:
        while done < stop:
            signals.check()  # one raised where it was swallowed stops the run here
            k = min(options.chunk_updates, num_updates - done)
            end = done + k
            t0 = time.perf_counter()
            what = f"the chunk of updates {done + 1}-{end}"
            with watch(what, rates.expected("chunk", k), save.saved_step):
                injected_stall(done, end)  # tests only; unset, an environment lookup
                new_state, metrics = backend.advance(state, k)
                metrics = {key: np.asarray(v) for key, v in metrics.items()}
                dt = time.perf_counter() - t0
                missing = [g for g in guarded if g not in metrics]
                if missing:
                    raise ValueError(
                        f"guarded metrics {missing} are not among the metrics the backend "
                        f"returned: {sorted(metrics)}"
                    )
                params = backend.params_of(new_state)
                check_finite(metrics, params, done, f"{ckpt.directory} @ {done}", guarded)
            rates.add("chunk", k, time.perf_counter() - t0)
            note = frozen.observe(metrics, done)
            if note:
                tqdm.write(note)
            shape = (len(seeds), k)
            evaluated = None
            every = options.eval_every
            if end == num_updates or (every and (end // every) > (done // every)):
                t1 = time.perf_counter()
                what = f"the evaluation after update {end}"
                with watch(what, rates.expected("eval", 1), save.saved_step):
                    evaluated = backend.evaluate(new_state, end)
                    evaluated = {key: np.asarray(v) for key, v in evaluated.items()}
                rates.add("eval", 1, time.perf_counter() - t1)
                for key, v in evaluated.items():
                    col = np.full(shape, np.nan)
                    col[:, -1] = v
                    metrics[key] = col
            sps = np.full(shape, k * backend.steps_per_update * len(seeds) / dt)
            extra = {"sps": sps, "wall_time": np.full(shape, time.perf_counter() - start)}
            new_rows = rows_from_chunk(metrics, seeds, done, ids, extra)
            for g in ctx.loggers:
                g.write(new_rows)
            rows.extend(new_rows)
            state, done = new_state, end
            if evaluated is not None:
                final_eval = evaluated
            chunk_index += 1
            if done >= stop or save.due(chunk_index):
                save(done, state)
            shown = metrics.get(backend.progress_metric)
            if shown is not None and np.isfinite(shown).any():  # else keep the last one shown
                recent = float(np.nanmean(shown))
            bar.set_postfix({"sps": f"{sps[0, 0]:.0f}", backend.progress_metric: f"{recent:.1f}"})
            bar.update(k)
    except KeyboardInterrupt:
        signals.quiet()  # stopping already: a second Ctrl-C must not cut the last save
        bar.close()
        save(done, state)
        print(
            f"\ninterrupted: checkpoint at update {done} in {ckpt.directory}; "
            "rerun with --resume to continue",
            flush=True,
        )
        raise
    finally:
        bar.close()
    return RunResult(state, rows, done, num_updates, final_eval, ckpt.directory)
