"""run_loop on a tiny NumPy backend: rows, resume, guard, interrupts, naming, strict meta."""

from __future__ import annotations

import ast
import glob
import json
import os
import pathlib
import re
import signal

import numpy as np
import orbax.checkpoint as ocp
import pytest

from cimppo_jax import compat
from cimppo_jax.runs import (
    Checkpointer,
    CSVLogger,
    NonFiniteError,
    RunOptions,
    TensorBoardLogger,
    read_jsonl,
    read_rows,
    run_loop,
)
from cimppo_jax.runs import loop as loop_module
from cimppo_jax.runs.backend import BackendDefaults


class CounterBackend(BackendDefaults):
    """Each update: ``n += 1; w = w / 2 + n``. ``loss`` is ``w``; ``score`` is ``w`` on even
    updates and NaN on odd ones (like the return of episodes that may not have ended).

    ``nan_at``: the update whose ``loss`` is NaN. ``interrupt_at``: ``advance`` raises
    ``KeyboardInterrupt`` when asked to start after this many updates. ``extra``: also
    return a metric ``extra`` (a column an earlier run did not have).
    """

    guarded_metrics = ("loss",)
    progress_metric = "score"

    def __init__(
        self,
        num_updates=6,
        seeds=(0, 1),
        ids=None,
        meta=None,
        nan_at=None,
        interrupt_at=None,
        extra=False,
    ):
        self.num_updates, self.steps_per_update = num_updates, 10
        self.seeds = list(seeds)
        self.ids = {"task": "count", "variant": "a"} if ids is None else ids
        self.meta = {"lr": 0.5} if meta is None else meta
        self.nan_at, self.interrupt_at, self.extra = nan_at, interrupt_at, extra
        self.closed = 0
        self.evaluated = []

    def init_state(self):
        return {"w": np.asarray(self.seeds, np.float32), "n": np.zeros(len(self.seeds), np.int32)}

    def advance(self, state, k):
        w, n = np.asarray(state["w"]), np.asarray(state["n"])
        if self.interrupt_at is not None and int(n[0]) == self.interrupt_at:
            raise KeyboardInterrupt
        loss, score = [], []
        for _ in range(k):
            n = n + 1
            w = w * 0.5 + n
            loss.append(np.where(n == self.nan_at, np.nan, w))
            score.append(np.where(n % 2 == 0, w, np.nan))
        metrics = {"loss": np.stack(loss, 1), "score": np.stack(score, 1)}
        if self.extra:
            metrics["extra"] = metrics["loss"] * 2
        return {"w": w, "n": n}, metrics

    def evaluate(self, state, update):
        self.evaluated.append(update)
        return {"eval_score": np.asarray(state["w"]) + update}

    def params_of(self, state):
        return {"w": state["w"]}

    def close(self):
        self.closed += 1


OPTS = dict(chunk_updates=2, progress=False)
TIMING = ("sps", "wall_time")


def plain(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def tmp_dirs(out):
    return glob.glob(os.path.join(out, "checkpoints", "*", "*orbax-checkpoint-tmp*"))


def test_rows_columns_and_eval_schedule(tmp_path):
    backend = CounterBackend()
    result = run_loop(backend, out_dir=tmp_path, options=RunOptions(eval_every=4, **OPTS))
    assert result.complete and result.updates_done == 6 and backend.closed == 1
    assert backend.evaluated == [4, 6]
    with open(tmp_path / "metrics.csv") as f:
        header = f.readline().strip().split(",")
    # ids, seed, update, then the metrics in the order first seen (evaluation columns from
    # the first evaluated chunk on)
    assert header == [
        "task",
        "variant",
        "seed",
        "update",
        "loss",
        "score",
        "sps",
        "wall_time",
        "eval_score",
    ]
    rows = read_rows(tmp_path / "metrics.csv")
    assert [(r["seed"], r["update"]) for r in rows[:4]] == [
        ("0", "1"),
        ("1", "1"),
        ("0", "2"),
        ("1", "2"),
    ]
    assert [r["eval_score"] != "" for r in rows] == [r["update"] in ("4", "6") for r in rows]
    assert rows[0]["score"] == ""  # NaN is an empty cell
    assert plain(read_jsonl(tmp_path / "metrics.jsonl"))[0] == {
        "task": "count",
        "variant": "a",
        "seed": 0,
        "update": 1,
        "loss": 1.0,
        "score": None,
    }
    assert np.allclose(result.final_eval["eval_score"], [r["eval_score"] for r in result.rows[-2:]])
    assert result.checkpoint_dir == os.path.join(str(tmp_path), "checkpoints", "count_a")


def test_resume_is_exact_and_refuses_overwrite(tmp_path):
    opts = RunOptions(eval_every=4, **OPTS)
    run_loop(CounterBackend(), out_dir=tmp_path / "a", options=opts)
    part = run_loop(
        CounterBackend(),
        out_dir=tmp_path / "b",
        options=RunOptions(stop_after=3, eval_every=4, **OPTS),
    )
    assert not part.complete and part.updates_done == 4  # whole chunks
    with pytest.raises(FileExistsError, match="resume"):
        run_loop(CounterBackend(), out_dir=tmp_path / "b", options=opts)
    rest = run_loop(CounterBackend(), out_dir=tmp_path / "b", resume=True, options=opts)
    assert rest.complete and [r["update"] for r in rest.rows] == [5, 5, 6, 6]
    for name in ("metrics.csv", "metrics.jsonl"):
        read = read_rows if name.endswith("csv") else read_jsonl
        assert plain(read(tmp_path / "a" / name)) == plain(read(tmp_path / "b" / name))


def test_resume_drops_rows_past_the_checkpoint(tmp_path):
    # checkpoint every 2 chunks: a crash in chunk 3 leaves rows 1-4 and a checkpoint at 2
    opts = RunOptions(checkpoint_every=2, chunk_updates=1, progress=False)
    with pytest.raises(KeyboardInterrupt):
        run_loop(CounterBackend(interrupt_at=3), out_dir=tmp_path, options=opts)
    assert [r["update"] for r in read_rows(tmp_path / "metrics.csv")][-1] == "3"
    run_loop(CounterBackend(), out_dir=tmp_path, resume=True, options=opts)
    updates = [int(r["update"]) for r in read_rows(tmp_path / "metrics.csv")]
    assert updates == [u for u in range(1, 7) for _ in (0, 1)]


def test_resume_checks_the_settings(tmp_path):
    run_loop(CounterBackend(), out_dir=tmp_path, options=RunOptions(stop_after=2, **OPTS))
    with pytest.raises(ValueError, match=r"lr was 0.5, now 0.1"):
        run_loop(
            CounterBackend(meta={"lr": 0.1}),
            out_dir=tmp_path,
            resume=True,
            options=RunOptions(**OPTS),
        )
    with pytest.raises(ValueError, match=r"chunk_updates was 2, now 3"):
        run_loop(
            CounterBackend(),
            out_dir=tmp_path,
            resume=True,
            options=RunOptions(chunk_updates=3, progress=False),
        )
    with pytest.raises(ValueError, match=r"seeds was \[0, 1\], now \[0, 2\]"):
        run_loop(
            CounterBackend(seeds=(0, 2)), out_dir=tmp_path, resume=True, options=RunOptions(**OPTS)
        )


def test_non_finite_guarded_metric_names_the_update(tmp_path):
    with pytest.raises(NonFiniteError, match=r"non-finite loss at update 3; .*count_a @ 2") as info:
        run_loop(CounterBackend(nan_at=3), out_dir=tmp_path, options=RunOptions(**OPTS))
    assert info.value.update == 3 and info.value.names == ("loss",)  # no message parsing
    assert Checkpointer(tmp_path / "checkpoints" / "count_a").latest_step() == 2
    # NaN in an unguarded metric (score on odd updates) does not stop a run
    assert run_loop(CounterBackend(), out_dir=tmp_path / "ok", options=RunOptions(**OPTS)).complete


def test_guarded_metric_must_exist(tmp_path):
    backend = CounterBackend()
    backend.guarded_metrics = ("loss", "los")
    with pytest.raises(ValueError, match=r"guarded metrics \['los'\] are not among"):
        run_loop(backend, out_dir=tmp_path, options=RunOptions(**OPTS))
    assert backend.closed == 1


def test_bad_backends_are_refused(tmp_path):
    with pytest.raises(ValueError, match="lacks .*'advance'"):
        run_loop(object(), out_dir=tmp_path)
    with pytest.raises(ValueError, match=r"reserved column names \['seed'\]"):
        run_loop(CounterBackend(ids={"seed": 1}), out_dir=tmp_path)


def test_checkpoint_folder_is_named_by_the_ids_in_order(tmp_path):
    backend = CounterBackend(ids={"zeta": "x", "alpha": 3, "path": "a/b"})
    result = run_loop(backend, out_dir=tmp_path, options=RunOptions(**OPTS))
    assert os.path.basename(result.checkpoint_dir) == "x_3_a-b"
    assert read_rows(tmp_path / "metrics.csv")[0]["path"] == "a/b"


def test_meta_is_strict_json(tmp_path):
    meta = {"lr": float("nan"), "clip": float("inf"), "widths": (32, 32)}
    run_loop(CounterBackend(meta=meta), out_dir=tmp_path, options=RunOptions(stop_after=2, **OPTS))
    (path,) = glob.glob(str(tmp_path / "checkpoints" / "count_a" / "2" / "meta" / "metadata"))
    text = pathlib.Path(path).read_text()
    saved = json.loads(text, parse_constant=lambda c: pytest.fail(f"bare {c} in {text}"))
    assert saved["lr"] is None and saved["clip"] is None and saved["widths"] == [32, 32]
    assert saved["versions"] == compat.versions()  # what wrote it: jax, brax, mujoco, ...
    # the same settings (NaN and all) resume
    result = run_loop(
        CounterBackend(meta=meta), out_dir=tmp_path, resume=True, options=RunOptions(**OPTS)
    )
    assert result.complete


def test_interrupt_after_a_saved_chunk_saves_nothing_twice(tmp_path, capsys):
    # Chunks of 2, a checkpoint after each: the interrupt comes at the start of the third
    # chunk, when update 4 is already saved (orbax refused to save it again).
    with pytest.raises(KeyboardInterrupt):
        run_loop(CounterBackend(interrupt_at=4), out_dir=tmp_path, options=RunOptions(**OPTS))
    assert capsys.readouterr().out.count("rerun with --resume") == 1
    assert Checkpointer(tmp_path / "checkpoints" / "count_a").latest_step() == 4
    assert not tmp_dirs(tmp_path)
    # and again right after a resume, before any new chunk ends (update 4 is on disk)
    with pytest.raises(KeyboardInterrupt):
        run_loop(
            CounterBackend(interrupt_at=4),
            out_dir=tmp_path,
            resume=True,
            options=RunOptions(**OPTS),
        )
    assert capsys.readouterr().out.count("rerun with --resume") == 1
    assert run_loop(
        CounterBackend(), out_dir=tmp_path, resume=True, options=RunOptions(**OPTS)
    ).complete


class FakeClock:
    """``time.perf_counter`` for the loop: each ``advance`` of the backend takes 10 s."""

    def __init__(self):
        self.now = 0.0

    def perf_counter(self):
        return self.now


def saved_steps(monkeypatch):
    steps = []
    save = Checkpointer.save

    def record(self, step, state, meta):
        steps.append(step)
        save(self, step, state, meta)

    monkeypatch.setattr(Checkpointer, "save", record)
    return steps


@pytest.mark.parametrize(
    "interval, stop_after, expected",
    [(0.0, None, [1, 2, 3, 4, 5, 6]), (25.0, None, [3, 6]), (25.0, 4, [3, 4]), (1e9, None, [6])],
)
def test_checkpoint_interval_skips_saves_but_never_the_last(
    tmp_path, monkeypatch, interval, stop_after, expected
):
    clock = FakeClock()
    monkeypatch.setattr(loop_module, "time", clock)
    steps = saved_steps(monkeypatch)

    class Timed(CounterBackend):
        def advance(self, state, k):
            clock.now += 10.0
            return super().advance(state, k)

    opts = RunOptions(chunk_updates=1, checkpoint_interval=interval, stop_after=stop_after,
                      progress=False)  # fmt: skip
    run_loop(Timed(), out_dir=tmp_path, options=opts)
    assert steps == expected


def test_a_multi_process_run_saves_every_due_chunk_whatever_the_interval(tmp_path, monkeypatch):
    # every process must save the same steps: no decision from a process's own clock
    monkeypatch.setattr(Checkpointer, "collective", property(lambda self: True))
    steps = saved_steps(monkeypatch)
    opts = RunOptions(chunk_updates=1, checkpoint_interval=1e9, progress=False)
    run_loop(CounterBackend(), out_dir=tmp_path, options=opts)
    assert steps == [1, 2, 3, 4, 5, 6]


def test_an_interrupt_saves_even_before_the_interval(tmp_path, monkeypatch):
    steps = saved_steps(monkeypatch)
    opts = RunOptions(chunk_updates=1, checkpoint_interval=1e9, progress=False)
    with pytest.raises(KeyboardInterrupt):
        run_loop(CounterBackend(interrupt_at=3), out_dir=tmp_path, options=opts)
    assert steps == [3]
    rest = run_loop(CounterBackend(), out_dir=tmp_path, resume=True, options=opts)
    assert rest.complete and steps == [3, 6]


@pytest.mark.parametrize("bad", [-1.0, float("inf"), float("nan"), "30", True])
def test_a_bad_checkpoint_interval_is_one_line(bad):
    with pytest.raises(ValueError, match="checkpoint interval must be seconds") as e:
        RunOptions(checkpoint_interval=bad)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_during_a_save_waits_for_it(tmp_path, monkeypatch, capsys, request, signum):
    # The signal comes once orbax has written step 2 but before the save has returned: the
    # loop must know that step 2 is saved (or it saves it again, which orbax refuses).
    original = ocp.CheckpointManager.wait_until_finished
    sent = []

    def wait_until_finished(self):
        original(self)
        if self.latest_step() == 2 and not sent:
            sent.append(signum)
            os.kill(os.getpid(), signum)

    monkeypatch.setattr(ocp.CheckpointManager, "wait_until_finished", wait_until_finished)
    # Python's own SIGINT handler, as in a terminal: an earlier test in this worker (wandb,
    # a notebook kernel client) may have left another one, which the loop does not replace.
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)
    request.addfinalizer(lambda: signal.signal(signal.SIGINT, outer))
    before = signal.getsignal(signum)
    with pytest.raises(KeyboardInterrupt):
        run_loop(CounterBackend(), out_dir=tmp_path, options=RunOptions(**OPTS))
    assert sent and signal.getsignal(signum) is before
    assert capsys.readouterr().out.count("interrupted: checkpoint at update 2") == 1
    assert Checkpointer(tmp_path / "checkpoints" / "count_a").latest_step() == 2
    assert not tmp_dirs(tmp_path)
    monkeypatch.undo()
    run_loop(CounterBackend(), out_dir=tmp_path, resume=True, options=RunOptions(**OPTS))
    updates = [int(r["update"]) for r in read_rows(tmp_path / "metrics.csv")]
    assert updates == [u for u in range(1, 7) for _ in (0, 1)]


def test_a_later_run_with_a_new_column_widens_the_file(tmp_path):
    run_loop(CounterBackend(), out_dir=tmp_path, options=RunOptions(**OPTS))
    run_loop(
        CounterBackend(ids={"task": "count", "variant": "b"}, extra=True),
        out_dir=tmp_path,
        options=RunOptions(**OPTS),
    )
    rows = read_rows(tmp_path / "metrics.csv")
    assert len(rows) == 24 and list(rows[0])[-1] == "extra"
    assert {r["extra"] for r in rows if r["variant"] == "a"} == {""}
    assert all(float(r["extra"]) == 2 * float(r["loss"]) for r in rows if r["variant"] == "b")


def test_explicit_loggers_and_the_tensorboard_option(tmp_path):
    pytest.importorskip("tensorboardX")
    only_csv = CSVLogger(tmp_path / "only.csv")
    opts = RunOptions(tensorboard=True, **OPTS)
    run_loop(CounterBackend(), out_dir=tmp_path, options=opts, loggers=[only_csv])
    assert len(read_rows(tmp_path / "only.csv")) == 12
    assert not (tmp_path / "metrics.csv").exists()
    assert glob.glob(str(tmp_path / "tensorboard" / "count_a" / "seed1" / "events.*"))
    # a TensorBoardLogger already given is not doubled
    tb = TensorBoardLogger(tmp_path / "tb")
    run_loop(CounterBackend(), out_dir=tmp_path / "x", options=opts, loggers=[tb])
    assert not (tmp_path / "x" / "tensorboard").exists()
    # no loggers at all, and a logger that is not one
    assert (
        len(
            run_loop(
                CounterBackend(), out_dir=tmp_path / "y", loggers=[], options=RunOptions(**OPTS)
            ).rows
        )
        == 12
    )
    assert not (tmp_path / "y" / "metrics.csv").exists()
    with pytest.raises(ValueError, match="loggers need write, truncate and close"):
        run_loop(CounterBackend(), out_dir=tmp_path / "z", loggers=[print])


def test_run_layer_names_no_algorithm():
    # The loop gets guard names, the progress metric and the run's name from the backend.
    words = re.compile(r"\b(policy_loss|episode_return|penalty|kernel|env)\b")
    runs = pathlib.Path(__file__).parent.parent / "cimppo_jax" / "runs"
    found = []
    for path in sorted(runs.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                found += [(path.name, m) for m in words.findall(node.value)]
    assert len(list(runs.glob("*.py"))) >= 5 and not found, found
