"""Faults lose nothing: damaged checkpoints fall back, torn logs are dropped, real signals.

The first tests damage real orbax checkpoints and log files of a tiny NumPy backend; the
last ones run :mod:`experiments.faults` for a few trials of each fault kind on the
Gymnasium runner (real subprocesses, real signals) and on the Brax runner (bit-exact).
"""

from __future__ import annotations

import os
import random
import signal
import warnings

import jax
import pytest
from test_runs_loop import OPTS, CounterBackend, plain

from cimppo_jax.runs import (
    Checkpointer,
    CheckpointRestoreError,
    DamagedCheckpointWarning,
    RunOptions,
    default_loggers,
    read_jsonl,
    read_rows,
    run_loop,
)
from experiments.faults.cli import campaign, schedule
from experiments.faults.harness import KINDS, check_logs, read_logs, train
from experiments.faults.inject import Crash, CrashAfter, run_trial

# End to end (subprocesses, whole runs): CI runs them with `pytest -m slow`.
pytestmark = pytest.mark.slow

RUN = os.path.join("checkpoints", "count_a")


def run(out, resume=False, **options):
    return run_loop(
        CounterBackend(), out_dir=out, resume=resume, options=RunOptions(**OPTS, **options)
    )


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    run(out)
    return plain(read_rows(out / "metrics.csv"))


def damage_data(step_dir):
    # The OCDBT manifest indexes every array: cut it and no array can be read.
    path = os.path.join(step_dir, "state", "manifest.ocdbt")
    os.truncate(path, os.path.getsize(path) // 2)


DAMAGES = {
    "truncated data index": damage_data,
    "deleted _METADATA": lambda d: os.remove(os.path.join(d, "state", "_METADATA")),
    "truncated JSON metadata": lambda d: os.truncate(os.path.join(d, "meta", "metadata"), 3),
}


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_a_damaged_latest_checkpoint_falls_back_with_one_line(tmp_path, reference, damage):
    run(tmp_path, stop_after=4)  # checkpoints 2 and 4
    DAMAGES[damage](str(tmp_path / RUN / "4"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run(tmp_path, resume=True)
    (warned,) = [w for w in caught if issubclass(w.category, DamagedCheckpointWarning)]
    text = str(warned.message)
    assert "\n" not in text and len(text) < 400, text
    assert "restored checkpoint 2;" in text and "4: " in text and "moved to damaged-4-0" in text
    assert [r["update"] for r in result.rows][:2] == [3, 3]  # replayed from update 2
    assert plain(read_rows(tmp_path / "metrics.csv")) == reference
    updates = [(r["seed"], r["update"]) for r in read_jsonl(tmp_path / "metrics.jsonl")]
    assert updates == [(s, u) for u in range(1, 7) for s in (0, 1)]
    # kept for inspection, out of orbax's way: the run saved step 4 again
    assert (tmp_path / RUN / "damaged-4-0").is_dir()
    assert Checkpointer(tmp_path / RUN).all_steps() == [4, 6]


def test_no_readable_checkpoint_is_one_error_and_moves_nothing(tmp_path):
    run(tmp_path, stop_after=4)
    for step in ("2", "4"):
        os.remove(str(tmp_path / RUN / step / "state" / "_METADATA"))
    with pytest.raises(
        CheckpointRestoreError, match=r"no checkpoint in .* restored \(step 4: .*; step 2: "
    ):
        run(tmp_path, resume=True)
    assert sorted(os.listdir(tmp_path / RUN)) == ["2", "4"]


def test_a_plain_restore_falls_back_without_moving(tmp_path):
    run(tmp_path, stop_after=4)
    damage_data(str(tmp_path / RUN / "4"))
    like = CounterBackend().init_state()
    with pytest.warns(DamagedCheckpointWarning, match="restored checkpoint 2;"):
        step, state, meta = Checkpointer(tmp_path / RUN).restore(like)
    assert step == meta["update"] == 2 and state["n"].tolist() == [2, 2]
    assert sorted(os.listdir(tmp_path / RUN)) == ["2", "4"]  # evaluation moves nothing


def test_fewer_than_two_checkpoints_kept_is_refused(tmp_path):
    with pytest.raises(ValueError, match="max_to_keep must be an int >= 2.*got 1"):
        Checkpointer(tmp_path, max_to_keep=1)


def test_a_resume_before_the_first_checkpoint_starts_over_without_duplicates(tmp_path):
    # rows of update 1 are written, then the run dies before its first checkpoint
    loggers = [*default_loggers(tmp_path), CrashAfter(1)]
    with pytest.raises(Crash):
        run_loop(CounterBackend(), out_dir=tmp_path, options=RunOptions(**OPTS), loggers=loggers)
    assert len(read_rows(tmp_path / "metrics.csv")) == 4  # updates 1 and 2 (one chunk)
    assert Checkpointer(tmp_path / RUN).latest_step() is None
    run(tmp_path, resume=True)
    for rows in (read_rows(tmp_path / "metrics.csv"), read_jsonl(tmp_path / "metrics.jsonl")):
        assert [int(r["update"]) for r in rows] == [u for u in range(1, 7) for _ in (0, 1)]


def test_rows_the_checkpoint_holds_but_the_log_lost_are_named(tmp_path):
    run(tmp_path, stop_after=2)
    path = tmp_path / "metrics.csv"
    data = path.read_bytes()
    os.truncate(path, data.rfind(b"\n", 0, len(data) - 1) + 5)  # seed 1's row of update 2
    with pytest.warns(UserWarning, match=r"metrics.csv: rows lost .* update 2 \(seed 1 ends at"):
        run(tmp_path, resume=True)


class SwallowingBackend(CounterBackend):
    """SIGTERM during update 3, whose ``KeyboardInterrupt`` something swallows (as JAX's
    garbage-collector callback does: 'Exception ignored in _xla_gc_callback')."""

    def advance(self, state, k):
        if int(state["n"][0]) == 2:
            try:
                os.kill(os.getpid(), signal.SIGTERM)
            except KeyboardInterrupt:
                pass
        return super().advance(state, k)


def test_a_swallowed_signal_still_stops_the_run_after_its_chunk(tmp_path, capsys):
    opts = RunOptions(chunk_updates=1, progress=False)
    with pytest.raises(KeyboardInterrupt, match="signal 15"):
        run_loop(SwallowingBackend(), out_dir=tmp_path, options=opts)
    assert capsys.readouterr().out.count("interrupted: checkpoint at update 3") == 1
    assert Checkpointer(tmp_path / RUN).latest_step() == 3


# ---------------------------------------------------------------------------------------
# The harness itself, a few trials per fault kind.


def assert_recovered(records):
    bad = [r for r in records if not (r["injected"] and r["recovered"])]
    assert not bad, bad
    assert sum(r["rows_lost"] + r["rows_duplicated"] + r["rows_glued"] for r in records) == 0


def cache_dir():
    return jax.config.jax_compilation_cache_dir  # conftest's, shared with children


def test_gym_runner_survives_real_signals_torn_logs_and_damage(tmp_path):
    kinds = ["sigkill@saving", "sigterm@running", "sigint@saving", "tear", "damage"]
    records = campaign("gym", 0, tmp_path, cache_dir(), seed=0, kinds=kinds, log=print)
    assert_recovered(records)
    assert [r["kind"] for r in records] == [k.partition("@")[0] for k in kinds]
    kill, term, intr = records[:3]
    assert kill["fault"]["returncode"] == -9 and kill["fault"]["during_save"]
    assert term["fault"]["returncode"] != 0 and intr["fault"]["returncode"] != 0
    assert not term["fault"]["tmp_left"] and not intr["fault"]["tmp_left"]  # save completed


def test_brax_runner_resumes_bit_exactly_after_a_damaged_checkpoint(tmp_path):
    records = campaign("brax", 0, tmp_path, cache_dir(), seed=1, kinds=["damage"])
    assert_recovered(records)
    assert all(r["exact"] for r in records)


def test_harness_checks_can_fail(tmp_path):
    # the checks see a lost, a duplicated and a glued row, and a changed value
    train("gym", tmp_path / "ref")
    ref = read_logs(tmp_path / "ref")
    assert check_logs("gym", tmp_path / "ref", ref)["rows_lost"] == 0
    path = tmp_path / "ref" / "metrics.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join([*lines[:4], lines[3], lines[4][:-1], *lines[5:]]))
    found = check_logs("gym", tmp_path / "ref", ref)
    assert found["rows_duplicated"] == 1 and found["rows_glued"] == 1 and found["rows_lost"] == 2
    assert not found["ordered"]
    rng = random.Random(0)
    assert len(schedule(7, rng)) == 7 and set(schedule(len(KINDS), rng)) == set(KINDS)
    with pytest.raises(ValueError, match="invalid fault tear@saving"):
        run_trial("gym", "tear@saving", tmp_path / "x", cache_dir(), ref, rng)


def test_a_stalled_run_is_caught_with_its_stacks_and_resumes(tmp_path):
    # a real child hangs inside a compiled program; the watchdog ends it (exit 75)
    records = campaign("gym", 0, tmp_path, cache_dir(), seed=2, kinds=["stall"], log=print)
    assert_recovered(records)
    (fault,) = [r["fault"] for r in records]
    assert fault["detected"] and fault["returncode"] == 75
