"""The stall watchdog: its rule, its thread, and a real process stopped by it and resumed.

The sweep CLI on every backend (a stall injected into a real run, detected, resumed) is in
``tests/test_stall_sweep.py`` (``-m slow``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import pytest
from test_runs_loop import OPTS, CounterBackend, plain

from cimppo_jax.runs import RunOptions, read_rows, run_loop
from cimppo_jax.runs.watchdog import (
    STALL_ENV,
    STALL_EXIT_CODE,
    STALL_MIN_SECONDS,
    Rates,
    Watchdog,
    allowed_seconds,
    injected_stall,
    parse_stall_timeout,
    stall_reports,
)

TESTS = os.path.dirname(os.path.abspath(__file__))


def test_a_phase_may_take_the_floor_or_k_times_its_expected_time():
    assert allowed_seconds(None, 900, 10) == 900  # nothing measured yet: the floor
    assert allowed_seconds(20.0, 900, 10) == 200
    assert allowed_seconds(200.0, 900, 10) == 2000
    assert allowed_seconds(0.5, 900, 10) == STALL_MIN_SECONDS  # a load spike is no stall
    assert allowed_seconds(0.01, 2, 10) == 2  # ... unless the floor is lower still


def test_rates_skip_the_compiling_chunk_and_scale_with_its_length():
    rates = Rates()
    assert rates.expected("chunk", 4) is None
    rates.add("chunk", 4, 60.0)  # the first chunk of this length compiles: not a rate
    assert rates.expected("chunk", 4) is None
    rates.add("chunk", 4, 4.0)
    rates.add("chunk", 4, 8.0)
    rates.add("chunk", 4, 400.0)
    assert rates.expected("chunk", 4) == pytest.approx(8.0)  # the median, 2 s per update
    assert rates.expected("chunk", 2) is None  # a new length compiles: the floor again
    rates.add("chunk", 2, 30.0)
    assert rates.expected("chunk", 2) == pytest.approx(4.0)


def test_bad_stall_settings_are_one_line_errors_naming_the_value():
    assert parse_stall_timeout("off") is None and parse_stall_timeout("OFF") is None
    assert parse_stall_timeout("60") == 60.0
    for bad in ("0", "-1", "soon", "inf", "nan"):
        with pytest.raises(ValueError, match=rf"positive number of seconds or 'off', got '{bad}'"):
            parse_stall_timeout(bad)
    with pytest.raises(ValueError, match="stall timeout must be seconds .* got 'off'"):
        RunOptions(stall_timeout="off")
    with pytest.raises(ValueError, match=r"got -5"):
        RunOptions(stall_timeout=-5)
    with pytest.raises(ValueError, match=r"stall factor must be a number >= 1, got 0.5"):
        RunOptions(stall_factor=0.5)
    assert RunOptions(stall_timeout=None).stall_timeout is None


def test_an_overrun_phase_is_reported_with_every_threads_stack(tmp_path):
    stalls = []
    dog = Watchdog(tmp_path, on_stall=lambda path, line: stalls.append((path, line)), poll=0.02)
    try:
        with dog.watch("a quick phase", 5.0, resume_from=3):
            pass  # ended in time: nothing
        with dog.watch("the chunk of updates 4-4", 0.2, resume_from=3):
            deadline = time.monotonic() + 30
            while not stalls and time.monotonic() < deadline:
                time.sleep(0.02)
    finally:
        dog.close()
    (path, line), *more = stalls
    assert not more and stall_reports(tmp_path) == [path]
    assert os.path.basename(path).startswith("stall-") and path.endswith(".txt")
    assert "\n" not in line and path in line and "rerun with --resume" in line
    assert "the chunk of updates 4-4" in line and "(update 3)" in line
    text = open(path).read()
    assert text.startswith("stalled: the chunk of updates 4-4\n")
    assert "last checkpoint: update 3" in text and f"exit code: {STALL_EXIT_CODE}" in text
    # faulthandler's dump: this thread (asleep in this test) and the watchdog's own
    assert "test_an_overrun_phase_is_reported" in text and "_report" in text
    assert "native stacks" in text  # from py-spy or gdb, or a line saying why not


def test_a_closed_watchdog_stops_its_thread(tmp_path):
    dog = Watchdog(tmp_path, on_stall=lambda *a: pytest.fail("no stall"), poll=0.02)
    dog.close()
    assert not any(
        t.name == "cimppo-stall-watchdog" and t.is_alive() for t in threading.enumerate()
    )


def test_the_injection_costs_nothing_unless_its_update_is_in_the_chunk(monkeypatch):
    monkeypatch.delenv(STALL_ENV, raising=False)
    injected_stall(0, 10)  # unset: returns at once
    monkeypatch.setenv(STALL_ENV, "3")
    injected_stall(3, 5)  # update 3 is the previous chunk's
    monkeypatch.setenv(STALL_ENV, "three")
    with pytest.raises(ValueError, match=rf"{STALL_ENV}='three'"):
        injected_stall(0, 5)


# A CounterBackend run, one update per chunk; the chunk of update 3 stalls inside a
# compiled program; the floor is 2 s (the backend needs no compilation).
CHILD = """
import sys
sys.path.insert(0, sys.argv[2])
from test_runs_loop import CounterBackend
from cimppo_jax.runs import RunOptions, run_loop
run_loop(CounterBackend(), out_dir=sys.argv[1],
         options=RunOptions(chunk_updates=1, progress=False, stall_timeout=2.0))
"""


@pytest.mark.slow  # a real process that stalls for a minute: the default group stays short
def test_a_stalled_process_writes_its_stacks_exits_with_its_code_and_resumes(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ, **{STALL_ENV: "3"}, PYTHONPATH=os.path.dirname(TESTS))
    t0 = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(out), TESTS],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    took = time.monotonic() - t0
    assert done.returncode == STALL_EXIT_CODE, done.stderr[-3000:]
    (path,) = stall_reports(out)
    (line,) = [x for x in done.stdout.splitlines() if x.startswith("stalled:")]
    assert "the chunk of updates 3-3" in line and path in line
    assert "rerun with --resume to continue from the last checkpoint (update 2)" in line
    text = open(path).read()
    assert "in sleep" in text and "injected_stall" in text  # the callback and the main thread
    assert took < 120, took  # 2 s of floor, imports and the stack tools
    # the rows before the stall are intact; a resume finishes them as an uninterrupted run
    rows = read_rows(out / "metrics.csv")
    assert [(int(r["seed"]), int(r["update"])) for r in rows] == [
        (s, u) for u in (1, 2) for s in (0, 1)
    ]
    one = RunOptions(**dict(OPTS, chunk_updates=1))
    run_loop(CounterBackend(), out_dir=out, resume=True, options=one)
    ref = tmp_path / "ref"
    run_loop(CounterBackend(), out_dir=ref, options=one)
    assert plain(read_rows(out / "metrics.csv")) == plain(read_rows(ref / "metrics.csv"))


def test_the_fair_comparison_passes_the_watchdog_on_and_says_a_run_stalled(
    tmp_path, monkeypatch, capsys
):
    from experiments.fair import stages
    from experiments.fair.cli import build_parser
    from experiments.fair.plan import make_plan

    out = tmp_path / "fair"
    args = build_parser().parse_args(
        ["--task", "Pendulum-v1", "--stall-timeout", "30", "--stall-factor", "3", "--out", str(out)]
    )
    plan = make_plan(args)
    entry = plan.entries[0]
    run_dir = out / "grid" / entry.name
    point = run_dir / "points" / "x=1"
    point.mkdir(parents=True)
    (point / "stall-20260101-000000.txt").write_text("stalled: ...")
    seen = []
    monkeypatch.setattr(stages, "_run_entry", lambda run, run_dir: seen.append(run.options))
    stages.run_stage(plan, "grid", [(entry.name, entry, entry.values, [0], str(run_dir))], False)
    (options,) = seen
    assert (options.stall_timeout, options.stall_factor) == (30, 3)
    printed = capsys.readouterr().out
    assert "stalled before (1x, the last: " in printed and "resuming from its last" in printed
    assert "resumed after 1 stall(s)" in printed
    # what the comparison records (and a resume compares) holds no watchdog setting
    assert "stall" not in str(plan.record)


def test_gym_targets_passes_the_watchdog_on_and_says_a_task_stalled(tmp_path, monkeypatch, capsys):
    from experiments import gym_targets, sweep

    (tmp_path / "pendulum").mkdir()
    (tmp_path / "pendulum" / "stall-20260101-000000.txt").write_text("stalled: ...")
    specs = []
    monkeypatch.setattr(sweep, "run_sweep", lambda spec: specs.append(spec) or 0)
    argv = ["--task", "pendulum", "--root", str(tmp_path), "--stall-timeout", "off"]
    assert gym_targets.main(argv) == 0
    (spec,) = specs
    assert spec.stall_timeout is None and "--stall-timeout off" in " ".join(spec.to_argv())
    assert "== pendulum: stalled before (1x" in capsys.readouterr().out
