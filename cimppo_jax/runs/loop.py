"""The chunked host loop shared by the Brax runner and the Gymnasium adapter's runner.

A backend supplies ``advance(state, num_updates) -> (state, metrics[S, K])`` and an
``evaluate(state, update) -> dict of [S]`` and this loop does the rest: progress bar,
CSV/JSONL rows, periodic evaluation, checkpoints after every chunk (atomic), exact resume,
Ctrl-C or SIGTERM (checkpoint, then stop) and the stop on a non-finite loss or parameter.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np
from tqdm.auto import tqdm

from cimppo_jax.runs.checkpoint import Checkpointer
from cimppo_jax.runs.guard import check_finite
from cimppo_jax.runs.metrics import MetricsLog, rows_from_chunk


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """How a run is driven from the host.

    Attributes:
      chunk_updates: updates per compiled call; also the logging and checkpoint grain.
        Resuming needs the same value (the compiled chunks must be the same programs).
      eval_every: deterministic evaluation every this many updates (rounded up to whole
        chunks); 0 evaluates only at the end.
      checkpoint_every: checkpoint every this many chunks (and always at the end).
      stop_after: stop (with a checkpoint) after this many updates in total; None runs on.
      progress: show a progress bar.
      tensorboard: also log to TensorBoard (needs tensorboardX).
    """

    chunk_updates: int = 10
    eval_every: int = 0
    checkpoint_every: int = 1
    stop_after: int | None = None
    progress: bool = True
    tensorboard: bool = False

    def __post_init__(self):
        for name in ("chunk_updates", "checkpoint_every"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if not isinstance(self.eval_every, int) or self.eval_every < 0:
            raise ValueError(f"eval_every must be an int >= 0, got {self.eval_every!r}")
        if self.stop_after is not None and (
            not isinstance(self.stop_after, int) or self.stop_after < 1
        ):
            raise ValueError(f"stop_after must be a positive int or None, got {self.stop_after!r}")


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


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def _install_sigterm() -> Callable[[], None]:
    """Turns SIGTERM into ``KeyboardInterrupt``; returns the function that undoes it."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None  # signal handlers can only be set from the main thread
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    return lambda: signal.signal(signal.SIGTERM, previous or signal.SIG_DFL)


def run_loop(
    *,
    init_state,
    advance: Callable,
    evaluate: Callable,
    params_of: Callable,
    num_updates: int,
    steps_per_update: int,
    seeds: Sequence[int],
    ids: dict,
    out_dir,
    resume: bool,
    options: RunOptions,
    meta: dict | None = None,
    extra_of: Callable | None = None,
) -> RunResult:
    """Drives ``advance`` in chunks; see the module docstring.

    Args:
      init_state: the fresh, seed-stacked state (also the template for a restore).
      advance: ``advance(state, k) -> (state, metrics)`` with metrics shaped ``[S, k]``.
      evaluate: ``evaluate(state, update) -> {name: [S]}`` (deterministic policy).
      params_of: ``state -> params`` (checked for non-finite values).
      num_updates: updates of the whole run.
      steps_per_update: env steps per update per seed (for steps/s).
      seeds: the seed of each row of the stacked state.
      ids: identifying columns (env, penalty, kernel) of every row.
      out_dir: run directory; ``metrics.csv`` and ``checkpoints/<ids>`` go there.
      resume: continue from the latest checkpoint; without it an existing checkpoint of
        the same run is an error (nothing is overwritten silently).
      options: :class:`RunOptions`.
      meta: extra JSON stored with every checkpoint (checked equal on resume).
      extra_of: ``metrics -> {name: [S, k]}`` for backend-specific columns.
    """
    name = "_".join(str(ids[k]) for k in ("env", "penalty", "kernel") if k in ids)
    ckpt = Checkpointer(os.path.join(os.fspath(out_dir), "checkpoints", name))
    log = MetricsLog(out_dir, tensorboard=options.tensorboard)
    meta = dict(meta or {}, chunk_updates=options.chunk_updates, seeds=list(map(int, seeds)))
    state, done, wall_offset = init_state, 0, 0.0
    if ckpt.latest_step() is not None:
        if not resume:
            raise FileExistsError(
                f"{ckpt.directory} already holds a checkpoint of this run; pass resume=True "
                "(--resume) to continue it, or choose another output directory"
            )
        _, state, saved = ckpt.restore(init_state)
        for key in ("chunk_updates", "seeds", *(meta.keys() - {"chunk_updates", "seeds"})):
            if saved.get(key) != meta.get(key):
                raise ValueError(
                    f"cannot resume {ckpt.directory}: {key} was {saved.get(key)!r}, "
                    f"now {meta.get(key)!r}"
                )
        done, wall_offset = int(saved["update"]), float(saved.get("wall_time", 0.0))
        log.truncate(ids, done)

    stop = num_updates if options.stop_after is None else min(num_updates, options.stop_after)
    rows: list = []
    final_eval = None
    bar = tqdm(total=num_updates, initial=done, disable=not options.progress,
               desc=name, unit="upd", dynamic_ncols=True)  # fmt: skip
    start = time.perf_counter() - wall_offset
    chunk_index = 0

    def save(update):
        ckpt.save(update, state, dict(meta, update=update, wall_time=time.perf_counter() - start))

    # SIGTERM (a scheduler's stop, `kill`) stops like Ctrl-C: checkpoint, then re-raise.
    restore_sigterm = _install_sigterm()
    recent = float("nan")
    try:
        while done < stop:
            k = min(options.chunk_updates, num_updates - done)
            t0 = time.perf_counter()
            new_state, metrics = advance(state, k)
            metrics = {key: np.asarray(v) for key, v in metrics.items()}
            dt = time.perf_counter() - t0
            check_finite(metrics, params_of(new_state), done, f"{ckpt.directory} @ {done}")
            evaluated = None
            end = done + k
            every = options.eval_every
            if end == num_updates or (every and (end // every) > (done // every)):
                evaluated = {key: np.asarray(v) for key, v in evaluate(new_state, end).items()}
                for key, v in evaluated.items():
                    col = np.full(metrics["policy_loss"].shape, np.nan)
                    col[:, -1] = v
                    metrics[key] = col
            sps = np.full(metrics["policy_loss"].shape, k * steps_per_update * len(seeds) / dt)
            extra = {"sps": sps,
                     "wall_time": np.full(sps.shape, time.perf_counter() - start)}  # fmt: skip
            if extra_of is not None:
                extra.update(extra_of(metrics))
            new_rows = rows_from_chunk(metrics, seeds, done, ids, extra)
            log.write(new_rows)
            rows.extend(new_rows)
            state, done = new_state, end
            if evaluated is not None:
                final_eval = evaluated
            chunk_index += 1
            if chunk_index % options.checkpoint_every == 0 or done >= stop:
                save(done)
            if np.isfinite(metrics["episode_return"]).any():  # else keep the last one shown
                recent = float(np.nanmean(metrics["episode_return"]))
            bar.set_postfix(sps=f"{sps[0, 0]:.0f}", ret=f"{recent:.1f}")
            bar.update(k)
    except KeyboardInterrupt:
        bar.close()
        save(done)
        print(f"\ninterrupted: checkpoint at update {done} in {ckpt.directory}; "
              "rerun with --resume to continue")  # fmt: skip
        raise
    finally:
        restore_sigterm()
        bar.close()
        log.close()
        ckpt.close()
    return RunResult(state, rows, done, num_updates, final_eval, ckpt.directory)
