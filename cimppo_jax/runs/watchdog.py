"""The stall watchdog: a run whose compiled chunk makes no progress stops, with its stacks.

A hang inside XLA's CPU runtime (every thread idle, forever) blocks the main thread where
no Python code runs, so the check lives in a thread of its own. :func:`run_loop
<cimppo_jax.runs.loop.run_loop>` tells it each phase it enters (the start, a chunk, an
evaluation, a checkpoint) with the time the phase may take (:func:`allowed_seconds`): a
generous floor where nothing is expected yet (the start, a chunk that compiles, a
checkpoint), else ``factor`` times the time expected from the rates measured so far in
the run (:class:`Rates`). A phase that overruns is a stall: the thread writes every
thread's Python stack (:mod:`faulthandler`) and, where ``py-spy`` or ``gdb`` is
installed, the native ones to ``<out>/stall-<time>.txt``, prints one line naming the file,
and ends the process with :data:`STALL_EXIT_CODE`. Rows and checkpoints are written
atomically after each chunk, so what is on disk stays intact and ``--resume`` continues
from the last checkpoint.

Tests inject a stall with :data:`STALL_ENV` (see :func:`injected_stall`); unset, it costs
one environment lookup per chunk and changes no compiled program.
"""

from __future__ import annotations

import contextlib
import datetime
import faulthandler
import glob
import os
import shutil
import statistics
import subprocess
import sys
import threading
import time

#: The exit status of a run stopped by the watchdog (sysexits' EX_TEMPFAIL: try again).
STALL_EXIT_CODE = 75
#: The time allowed where nothing is expected yet, seconds: the start, the first chunk
#: (it compiles: minutes for the largest programs here on 2 busy cores), a checkpoint.
DEFAULT_STALL_TIMEOUT = 900.0
#: A chunk or evaluation with a measured rate may take this many times its expected time.
DEFAULT_STALL_FACTOR = 10.0
#: ... but at least this long, seconds (or the floor, if lower).
STALL_MIN_SECONDS = 60.0
#: Test only: the chunk that computes this update (1-based) stalls (see injected_stall).
STALL_ENV = "CIMPPO_TEST_STALL_AT_UPDATE"
#: Test only: how long the injected stall sleeps, seconds (default an hour).
STALL_SECONDS_ENV = "CIMPPO_TEST_STALL_SECONDS"
#: How long the native stack tools may take before they are skipped, seconds.
NATIVE_DUMP_TIMEOUT = 120.0


def parse_stall_timeout(text) -> float | None:
    """``"off"`` -> ``None``; else a positive number of seconds (a one-line error if not)."""
    if isinstance(text, str) and text.strip().lower() == "off":
        return None
    try:
        value = float(text)
    except (TypeError, ValueError):
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise ValueError(
            f"stall timeout must be a positive number of seconds or 'off', got {text!r}"
        )
    return value


def stall_timeout_type(text: str) -> float | None:
    """``--stall-timeout``'s argparse type: :func:`parse_stall_timeout`, its error kept."""
    import argparse

    try:
        return parse_stall_timeout(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def check_stall_options(timeout, factor) -> None:
    """Raises a one-line ``ValueError`` on a bad floor (``None`` or seconds > 0) or factor
    (a number >= 1)."""
    if timeout is not None and (
        isinstance(timeout, (bool, str)) or not isinstance(timeout, (int, float))
    ):
        raise ValueError(f"stall timeout must be seconds (a number > 0) or None, got {timeout!r}")
    if timeout is not None:
        parse_stall_timeout(timeout)
    if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not factor >= 1:
        raise ValueError(f"stall factor must be a number >= 1, got {factor!r}")
    if factor == float("inf"):
        raise ValueError(f"stall factor must be finite, got {factor!r}")


def allowed_seconds(expected: float | None, floor: float, factor: float) -> float:
    """The time a phase may take: the floor when nothing is expected yet (the start, the
    first chunk of a length: it compiles, a checkpoint), else ``factor * expected``, but at
    least :data:`STALL_MIN_SECONDS` (or the floor, if lower: a load spike on a busy machine
    must not stop a healthy run of sub-second chunks)."""
    if expected is None:
        return floor
    return max(min(floor, STALL_MIN_SECONDS), factor * expected)


class Rates:
    """Seconds per unit of work measured so far, per kind of phase (``"chunk"``: per
    update; ``"eval"``: per evaluation).

    The first phase of a kind and size compiles (the backends cache one program per chunk
    length), so it is not a measure of the rate: :meth:`add` skips it.
    """

    def __init__(self):
        self._seen: set = set()
        self._per_unit: dict = {}

    def add(self, kind: str, size: int, seconds: float) -> None:
        if (kind, size) not in self._seen:
            self._seen.add((kind, size))
            return
        self._per_unit.setdefault(kind, []).append(seconds / max(size, 1))

    def expected(self, kind: str, size: int) -> float | None:
        """``size`` units at the median rate measured so far; ``None`` when none was, or
        when this size was never run (it compiles now)."""
        measured = self._per_unit.get(kind)
        if not measured or (kind, size) not in self._seen:
            return None
        return statistics.median(measured) * size


def stall_reports(out_dir) -> list[str]:
    """The stall files a run directory holds, oldest first."""
    return sorted(glob.glob(os.path.join(os.fspath(out_dir), "stall-*.txt")))


def _native_stacks(pid: int, f) -> None:
    """Appends the native stacks of ``pid`` to the open file ``f``.

    py-spy shows Python and native frames together, gdb native ones. Both stop every thread
    of the process while they read it, this one included: their output goes straight to
    the file (a pipe this thread would read could fill up and stop them for good) and
    their time limit is kept by ``timeout``, a process of its own.
    """
    tools = []
    if shutil.which("py-spy"):
        tools.append(["py-spy", "dump", "--native", "--pid", str(pid)])
    if shutil.which("gdb"):
        tools.append(["gdb", "-batch", "-nx", "-ex", "thread apply all bt", "-p", str(pid)])
    if not tools:
        f.write("native stacks: skipped (neither py-spy nor gdb is installed)\n")
        return
    limit = ["timeout", "-k", "5", str(int(NATIVE_DUMP_TIMEOUT))] if shutil.which("timeout") else []
    for cmd in tools:
        f.write(f"native stacks ({' '.join(cmd)}):\n")
        f.flush()
        try:
            code = subprocess.call(
                [*limit, *cmd],
                stdout=f,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                timeout=None if limit else NATIVE_DUMP_TIMEOUT,
            )
        except (OSError, subprocess.TimeoutExpired) as e:
            f.write(f"skipped ({type(e).__name__}: {e})\n")
            continue
        f.write(f"(exit {code})\n")
        f.flush()
        if code == 0:
            return


def write_stall_report(path, header: dict, native: bool = True) -> str:
    """Writes ``header`` (``key: value`` lines), every thread's Python stack and, with
    ``native``, the native stacks to ``path``; returns ``path``."""
    with open(path, "w") as f:
        for key, value in header.items():
            f.write(f"{key}: {value}\n")
        f.write("\nPython stacks (faulthandler, most recent call first):\n")
        f.flush()
        faulthandler.dump_traceback(file=f, all_threads=True)
        f.flush()
        if native:
            f.write("\n")
            _native_stacks(os.getpid(), f)
        f.flush()
        os.fsync(f.fileno())
    return path


def _exit_stalled(path: str, line: str) -> None:
    print(line, flush=True)
    with contextlib.suppress(Exception):
        sys.stderr.flush()
    os._exit(STALL_EXIT_CODE)


class Watchdog:
    """A daemon thread that ends the process when a watched phase overruns.

    ``with watchdog.watch(what, seconds, resume_from=step):`` arms it for the block;
    ``on_stall(path, line)`` is called once a report is written (default: print ``line``
    and ``os._exit(STALL_EXIT_CODE)``). ``native=False`` skips the native stack tools.
    """

    def __init__(self, out_dir, *, on_stall=None, native: bool = True, poll: float = 1.0):
        self.out_dir = os.fspath(out_dir)
        self._on_stall = on_stall or _exit_stalled
        self._native, self._poll = native, poll
        self._cond = threading.Condition()
        self._phase = None  # (generation, what, started, limit, resume_from)
        self._generation = 0
        self._closed = False
        self._thread = threading.Thread(target=self._watch, name="cimppo-stall-watchdog")
        self._thread.daemon = True
        self._thread.start()

    @contextlib.contextmanager
    def watch(self, what: str, seconds: float, resume_from=None):
        with self._cond:
            self._generation += 1
            self._phase = (self._generation, what, time.monotonic(), float(seconds), resume_from)
            self._cond.notify_all()
        try:
            yield
        finally:
            with self._cond:
                self._phase = None
                self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5)

    def _watch(self) -> None:
        with self._cond:
            while not self._closed:
                phase = self._phase
                if phase is None:
                    self._cond.wait(self._poll)
                    continue
                _, what, started, limit, resume_from = phase
                left = started + limit - time.monotonic()
                if left > 0:
                    self._cond.wait(min(left, self._poll))
                    continue
                if self._phase is phase:  # still the same phase: it overran
                    break
            else:
                return
        self._report(what, started, limit, resume_from)

    def _report(self, what, started, limit, resume_from) -> None:
        elapsed = time.monotonic() - started
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        os.makedirs(self.out_dir, exist_ok=True)
        path = os.path.join(self.out_dir, f"stall-{stamp}.txt")
        n = 1
        while os.path.exists(path):  # two stalls in one second: keep both
            path = os.path.join(self.out_dir, f"stall-{stamp}-{n}.txt")
            n += 1
        where = "none yet" if resume_from is None else f"update {resume_from}"
        write_stall_report(
            path,
            {
                "stalled": what,
                "seconds": f"{elapsed:.0f} (allowed {limit:.0f})",
                "last checkpoint": where,
                "pid": os.getpid(),
                "command": " ".join(sys.argv),
                "exit code": STALL_EXIT_CODE,
            },
            native=self._native,
        )
        line = (
            f"stalled: {what} made no progress in {elapsed:.0f} s (allowed {limit:.0f} s); "
            f"every thread's stack is in {path}; rerun with --resume to continue from the "
            f"last checkpoint ({where})"
        )
        self._on_stall(path, line)


def injected_stall(first_update: int, last_update: int) -> None:
    """Test only: blocks inside a compiled program when :data:`STALL_ENV` names an update in
    ``(first_update, last_update]``, as a hang in XLA does: a ``jax.pure_callback`` that
    sleeps :data:`STALL_SECONDS_ENV` seconds (default 3600). Unset: returns at once."""
    at = os.environ.get(STALL_ENV)
    if not at:
        return
    try:
        update = int(at)
        seconds = float(os.environ.get(STALL_SECONDS_ENV) or 3600.0)
    except ValueError:
        raise ValueError(
            f"{STALL_ENV}={at!r} / {STALL_SECONDS_ENV}="
            f"{os.environ.get(STALL_SECONDS_ENV)!r}: need an update (int) and seconds"
        ) from None
    if not first_update < update <= last_update:
        return
    import jax
    import jax.numpy as jnp

    def sleep(x):
        time.sleep(seconds)
        return x

    program = jax.jit(lambda x: jax.pure_callback(sleep, jax.ShapeDtypeStruct((), jnp.int32), x))
    jax.block_until_ready(program(jnp.int32(update)))
