"""The faults: a signal to a real run, a torn log line, a damaged checkpoint; then one
trial's resume and checks."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import warnings

from cimppo_jax.runs import DamagedCheckpointWarning, default_loggers
from cimppo_jax.runs.watchdog import STALL_ENV, STALL_EXIT_CODE, stall_reports
from experiments.faults.harness import (
    KINDS,
    NUM_UPDATES,
    REPO,
    STALL_TIMEOUT,
    check_logs,
    checkpoint_dir,
    saved_steps,
    saving,
    train,
)

SIGNALS = {"sigkill": signal.SIGKILL, "sigterm": signal.SIGTERM, "sigint": signal.SIGINT}


def child_command(runner: str, out_dir, cache_dir, stall_timeout=None) -> list:
    stall = [] if stall_timeout is None else ["--child-stall-timeout", str(stall_timeout)]
    return [
        sys.executable,
        "-m",
        "experiments.faults",
        "--child",
        runner,
        "--out",
        os.fspath(out_dir),
        "--cache-dir",
        os.fspath(cache_dir),
        *stall,
    ]


def inject_stall(runner, out_dir, cache_dir, rng, timeout=900) -> dict:
    """A real run in a subprocess whose chunk of a random update hangs inside a compiled
    program (the watchdog's test injection, :data:`~cimppo_jax.runs.watchdog.STALL_ENV`);
    ``detected``: it exited with the stall code and left its report (the stacks)."""
    at = rng.randint(2, NUM_UPDATES[runner])  # 2: no rate measured yet, the floor applies
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([REPO, os.environ.get("PYTHONPATH", "")]),
        **{STALL_ENV: str(at)},
    )
    t0 = time.monotonic()
    with open(os.path.join(out_dir, "child.log"), "w") as log:
        try:
            code = subprocess.call(
                child_command(runner, out_dir, cache_dir, STALL_TIMEOUT),
                cwd=REPO,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                timeout=timeout,
            )
        except subprocess.TimeoutExpired:
            code = None  # not caught: the finding (the child was killed)
    reports = stall_reports(out_dir)
    header = {}
    if reports:
        with open(reports[-1]) as f:
            for line in f:
                if not line.strip():
                    break
                key, _, value = line.partition(": ")
                header[key] = value.strip()
    return dict(
        stalled_at=at,
        returncode=code,
        detected=code == STALL_EXIT_CODE and bool(reports),
        seconds=header.get("seconds"),
        last_checkpoint=header.get("last checkpoint"),
        child_seconds=round(time.monotonic() - t0, 1),
        sent_at_update=max(saved_steps(out_dir), default=0),
    )


MOMENTS = ("startup", "running", "saving")


def inject_signal(runner, kind, out_dir, cache_dir, rng, moment=None, timeout=300) -> dict:
    """Starts a real run in a subprocess and sends it ``kind``'s signal at a random moment
    (of ``moment``, default drawn: before its first checkpoint, while it runs, or while
    it writes a checkpoint)."""
    num = NUM_UPDATES[runner]
    moment = moment or rng.choices(MOMENTS, weights=[1, 3, 3])[0]
    target = rng.randint(1, num - 2)  # the checkpoint after which to strike
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([REPO, os.environ.get("PYTHONPATH", "")]))
    # A child inherits an ignored SIGINT (as in a background job) and Python keeps it
    # ignored; one with a handler here is reset to the default at exec: Ctrl-C again.
    previous = signal.getsignal(signal.SIGINT)
    if previous is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    with open(os.path.join(out_dir, "child.log"), "w") as log:
        t0 = time.monotonic()
        try:
            child = subprocess.Popen(
                child_command(runner, out_dir, cache_dir),
                cwd=REPO,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        finally:
            if previous is signal.SIG_IGN:
                signal.signal(signal.SIGINT, previous)
        info = dict(moment=moment, during_save=False, sent_at_update=None)
        try:
            if moment == "startup":
                time.sleep(rng.uniform(0.0, 3.0))
            else:
                while max(saved_steps(out_dir), default=0) < target:
                    if child.poll() is not None or time.monotonic() - t0 > timeout:
                        break
                    time.sleep(0.005)
                if moment == "running":
                    time.sleep(rng.uniform(0.0, 0.3))
                else:
                    while not saving(out_dir) and child.poll() is None:
                        time.sleep(0.0005)  # a save takes milliseconds
                    info["during_save"] = saving(out_dir)
            info["sent_at_update"] = max(saved_steps(out_dir), default=0)
            info["child_finished_first"] = child.poll() is not None
            if child.poll() is None:
                child.send_signal(SIGNALS[kind])
            child.wait(timeout=timeout)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
    info["returncode"] = child.returncode
    info["tmp_left"] = saving(out_dir)
    return info


class Crash(Exception):
    """Stands for a kill right after the log files got an update's rows."""


class CrashAfter:
    """A logger (last in the list) that stops the run once update ``update`` is logged."""

    def __init__(self, update):
        self.update = update

    def write(self, rows):
        if any(r["update"] == self.update for r in rows):
            raise Crash(f"stopped after logging update {self.update}")

    def truncate(self, ids, after_update):
        return 0

    def close(self):
        pass


def inject_tear(runner, out_dir, rng) -> dict:
    """Rows of update ``m + 1`` logged, its checkpoint not written; then a torn last line."""
    m = rng.randint(1, NUM_UPDATES[runner] - 2)
    try:
        train(runner, out_dir, loggers=[*default_loggers(out_dir), CrashAfter(m + 1)])
    except Crash:
        pass
    name = rng.choice(["metrics.csv", "metrics.jsonl"])
    path = os.path.join(out_dir, name)
    data = open(path, "rb").read()
    start = data.rfind(b"\n", 0, len(data) - 1) + 1  # the last line's first byte
    cut = rng.randint(start, len(data) - 1)  # at least its newline goes
    os.truncate(path, cut)
    return dict(file=name, checkpoint=m, line_bytes=len(data) - start, kept_bytes=cut - start)


def inject_damage(runner, out_dir, rng) -> dict:
    """A clean stop at update ``m``; then one file of checkpoint ``m`` truncated or deleted."""
    m = rng.randint(2, NUM_UPDATES[runner] - 1)
    train(runner, out_dir, stop_after=m)
    step_dir = os.path.join(checkpoint_dir(out_dir), str(m))
    files = sorted(
        os.path.relpath(os.path.join(root, f), step_dir)
        for root, _, names in os.walk(step_dir)
        for f in names
    )
    target = rng.choice(files)
    path = os.path.join(step_dir, target)
    size = os.path.getsize(path)
    if rng.random() < 0.5 or size == 0:
        os.remove(path)
        how = "deleted"
    else:
        os.truncate(path, rng.randint(0, size - 1))
        how = "truncated"
    return dict(checkpoint=m, file=target, how=how, size=size)


def resume(runner, out_dir) -> dict:
    """Resumes the run in ``out_dir`` to the end, recording the library's warnings."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = train(runner, out_dir, resume=True)
    damaged = [str(w.message) for w in caught if issubclass(w.category, DamagedCheckpointWarning)]
    first = result.rows[0]["update"] - 1 if result.rows else result.updates_done
    return dict(
        complete=result.complete,
        resumed_from=first,
        fallback_warnings=damaged,
        warnings=[str(w.message)[:300] for w in caught],
    )


def run_trial(runner, kind, trial_dir, cache_dir, reference, rng) -> dict:
    """One fault of ``kind`` (a signal may name its moment: ``"sigkill@saving"``), the
    resume, and the checks: a JSON-able record."""
    os.makedirs(trial_dir, exist_ok=True)
    t0 = time.monotonic()
    kind, _, moment = kind.partition("@")
    if moment and (kind not in SIGNALS or moment not in MOMENTS):
        raise ValueError(
            f"invalid fault {kind}@{moment}; a moment goes with a signal: {list(SIGNALS)} "
            f"@ {list(MOMENTS)}"
        )
    record = dict(runner=runner, kind=kind)
    if kind in SIGNALS:
        record["fault"] = inject_signal(runner, kind, trial_dir, cache_dir, rng, moment or None)
    elif kind == "tear":
        record["fault"] = inject_tear(runner, trial_dir, rng)
    elif kind == "damage":
        record["fault"] = inject_damage(runner, trial_dir, rng)
    elif kind == "stall":
        record["fault"] = inject_stall(runner, trial_dir, cache_dir, rng)
    else:
        raise ValueError(f"unknown fault kind {kind!r}; valid choices are {list(KINDS)}")
    # A signal counts once it reached a running child and stopped it (a run that ends
    # normally, returncode 0, was not stopped: nothing was injected).
    fault = record["fault"]
    record["injected"] = not fault.get("child_finished_first", False) and (
        fault.get("returncode", 1) != 0
    )
    try:
        record["resume"] = resume(runner, trial_dir)
    except Exception as e:  # a resume that needs a hand edit: the finding to report
        record["resume"] = dict(complete=False, error=f"{type(e).__name__}: {e}"[:2000])
    record.update(check_logs(runner, trial_dir, reference))
    record["fallback_ok"] = fallback_ok(record)
    record["recovered"] = bool(
        record["resume"].get("complete")
        and record["rows_lost"] == record["rows_duplicated"] == record["rows_glued"] == 0
        and record["ordered"]
        and record["exact"] is not False
        and record["fallback_ok"]
        and record["fault"].get("detected", True)  # a stall: caught, its stacks on disk
    )
    record["seconds"] = round(time.monotonic() - t0, 2)
    return record


def fallback_ok(record) -> bool:
    """A damaged checkpoint: either it still reads (no warning, resumed from it) or one
    one-line warning and a resume from the step before, the damaged one set aside."""
    res, fault = record["resume"], record["fault"]
    if not res.get("complete"):
        return False
    if record["kind"] != "damage":
        return not res["fallback_warnings"]
    m, warned = fault["checkpoint"], res["fallback_warnings"]
    if not warned:
        return res["resumed_from"] == m
    return (
        len(warned) == 1
        and "\n" not in warned[0]
        and res["resumed_from"] == m - 1
        and f"restored checkpoint {m - 1};" in warned[0]
    )
