"""``--seed-batch N``: the fresh stage runs its seeds N at a time, each batch a run directory
of its own; the report reads them as one stage, and a rerun continues, batch by batch."""

from __future__ import annotations

import json
import os

import pytest
from test_fair_reuse import TINY

from experiments import fair
from experiments.fair import plan as fair_plan
from experiments.fair.rows import seed_batches, stage_rows


def _entry(name):
    # An entry whose training the test records instead of running.
    from types import SimpleNamespace

    from cimppo_jax.runs.loop import RunOptions
    from cimppo_jax.sweep.run import Run

    config = SimpleNamespace(env="Pendulum-v1", num_updates=2, steps_per_update=8)
    run = Run("gym", "Pendulum-v1", name, "gaussian", config, (0,), RunOptions(), {"x": (0.1,)})
    return fair_plan.Entry(run)


def test_seed_batches_split_in_order():
    assert seed_batches([100, 101, 102, 103, 104], 2) == [[100, 101], [102, 103], [104]]
    assert seed_batches([7], 3) == [[7]]
    with pytest.raises(SystemExit):
        fair.main([*TINY, "--seed-batch", "0", "--out", "/nonexistent/never"])


@pytest.mark.slow
def test_fresh_seeds_in_batches(tmp_path, capsys):
    out = tmp_path / "batched"
    argv = [*TINY[: TINY.index("--stage")], "--fresh-seeds", "100..102", "--seed-batch", "2"]
    argv += ["--out", str(out)]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fair_plan, "GRIDS", {"clip": (0.1, 0.3)})
        assert fair.main(argv) == 0
        fresh = out / "fresh" / "clip"
        batches = json.loads((fresh / "batches.json").read_text())["batches"]
        assert batches == [[100, 101], [102]]
        for b in ("seeds=100-101", "seeds=102-102"):
            assert (fresh / b / "metrics.csv").exists() and (fresh / b / "checkpoints").exists()
        best = json.loads((out / "picks.json").read_text())["entries"]["clip"]["best"]
        rows = stage_rows(fresh, "epsilon", [best])
        assert {int(r["seed"]) for r in rows} == {100, 101, 102}
        report = json.loads((out / "report.json").read_text())
        assert report["fresh"]["clip"]["complete"]
        capsys.readouterr()
        assert fair.main(argv) == 0  # the same command: everything finished, nothing reruns
        assert "finished earlier, skipped" in capsys.readouterr().out


def test_batches_run_batch_major_across_entries(tmp_path, monkeypatch, capsys):
    # Every entry's first batch before any entry's second: a stage cut short leaves every
    # entry with the same seeds finished. The training itself is recorded, not run.
    from types import SimpleNamespace

    from experiments.fair import stages

    calls = []
    monkeypatch.setattr(stages, "run_complete", lambda *a: False)
    monkeypatch.setattr(stages, "diverged_points", lambda *a: {})
    monkeypatch.setattr(stages, "_run_entry", lambda run, d: calls.append((d, list(run.seeds))))
    entries = [_entry(n) for n in ("clip", "kl")]
    plan = SimpleNamespace(run_order=["kl", "clip"], seed_batch=2, kind="gym", keep_rows=None)
    plan.stall_timeout, plan.stall_factor = None, 10.0
    jobs = [(e.name, e, (0.1,), [5, 6, 7], str(tmp_path / e.name)) for e in entries]
    stages.run_stage(plan, "fresh", jobs, progress=False)
    order = [(d.split("/")[-2], d.split("/")[-1], s) for d, s in calls]
    assert order == [
        ("kl", "seeds=5-6", [5, 6]),
        ("clip", "seeds=5-6", [5, 6]),
        ("kl", "seeds=7-7", [7]),
        ("clip", "seeds=7-7", [7]),
    ]
    assert "[fresh 1/4] kl seeds=5-6" in capsys.readouterr().out
    # The grid stage is never batched.
    calls.clear()
    stages.run_stage(plan, "grid", [jobs[0]], progress=False)
    assert calls == [(jobs[0][4], [5, 6, 7])]


def test_kept_rows_continue_a_comparison_in_an_empty_out(tmp_path, monkeypatch, capsys):
    """``--keep-rows DIR``: each batch's rows go to DIR as it finishes (never its
    checkpoints; a differing file already there is left, with one line), and an empty
    ``--out`` restored from DIR skips every batch that finished, running only the rest."""
    from types import SimpleNamespace

    from experiments.fair import keep, stages

    ran = []

    def fake_run(run, d):
        seeds = list(run.seeds)
        ran.append((d.split("/")[-1], seeds))
        rows = "".join(f"{s},{u}\n" for s in seeds for u in (1, 2))
        os.makedirs(os.path.join(d, "checkpoints"), exist_ok=True)
        with open(os.path.join(d, "metrics.csv"), "w") as f:
            f.write("seed,update\n" + rows)

    def complete(d, field, values, seeds, n):
        path = os.path.join(d, "metrics.csv")
        return os.path.exists(path) and len(open(path).read().splitlines()) == 1 + 2 * len(seeds)

    monkeypatch.setattr(stages, "_run_entry", fake_run)
    monkeypatch.setattr(stages, "run_complete", complete)
    monkeypatch.setattr(stages, "diverged_points", lambda *a: {})
    entry = _entry("clip")

    def plan_in(out, kept):
        plan = SimpleNamespace(run_order=[], seed_batch=2, kind="gym", keep_rows=str(kept))
        plan.stall_timeout, plan.stall_factor, plan.out = None, 10.0, str(out)
        return plan

    kept, first = tmp_path / "kept", tmp_path / "first"
    first.mkdir()
    (first / "config.json").write_text('{"task": "t"}')
    job = ("clip", entry, (0.1,), [5, 6, 7], str(first / "fresh" / "t" / "clip"))
    stages.run_stage(plan_in(first, kept), "fresh", [job], progress=False)
    rows = kept / "rows" / "fresh" / "t" / "clip"
    assert sorted(p.name for p in rows.iterdir()) == ["batches.json", "seeds=5-6", "seeds=7-7"]
    assert (rows / "seeds=5-6" / "metrics.csv").read_text().count("\n") == 5
    assert not (rows / "seeds=5-6" / "checkpoints").exists()
    assert (kept / "config.json").read_text() == '{"task": "t"}'
    # A fresh clone: the kept rows restored, nothing reruns.
    second = tmp_path / "second"
    assert keep.restore(str(kept), str(second)) == 4  # config, batches and two batches
    ran.clear()
    job2 = ("clip", entry, (0.1,), [5, 6, 7], str(second / "fresh" / "t" / "clip"))
    stages.run_stage(plan_in(second, kept), "fresh", [job2], progress=False)
    assert ran == []
    assert capsys.readouterr().out.count("finished earlier, skipped") == 2
    # Only the first batch kept: the second runs again, the first does not.
    (rows / "seeds=7-7" / "metrics.csv").unlink()
    third = tmp_path / "third"
    keep.restore(str(kept), str(third))
    job3 = ("clip", entry, (0.1,), [5, 6, 7], str(third / "fresh" / "t" / "clip"))
    stages.run_stage(plan_in(third, kept), "fresh", [job3], progress=False)
    assert ran == [("seeds=7-7", [7])]
    # A kept file that differs is never overwritten: one line names it.
    (third / "fresh" / "t" / "clip" / "seeds=5-6" / "metrics.csv").write_text("seed,update\n")
    keep.keep(str(third), str(third / "fresh" / "t" / "clip" / "seeds=5-6"), str(kept))
    assert "differs" in capsys.readouterr().out
    assert (rows / "seeds=5-6" / "metrics.csv").read_text().count("\n") == 5


def test_keep_rows_of_another_comparison_is_refused_before_anything_is_written(tmp_path, capsys):
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "config.json").write_text(json.dumps({"task": "Pendulum-v1", "entries": ["kl"]}))
    out = tmp_path / "out"
    with pytest.raises(SystemExit):
        fair.main([*TINY, "--keep-rows", str(kept), "--out", str(out)])
    assert f"--keep-rows {str(kept)!r} holds another comparison" in capsys.readouterr().err
    assert not out.exists()


def test_keep_rows_are_never_restored_into_a_folder_of_other_files(tmp_path, capsys):
    kept = tmp_path / "kept"
    (kept / "rows").mkdir(parents=True)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(SystemExit):
        fair.main([*TINY, "--keep-rows", str(kept), "--out", str(out)])
    assert "is not empty and holds no config.json" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_the_committed_bipedal_run_still_plans_as_recorded():
    # The 5M-step BipedalWalker comparison continues from its committed rows: the command of
    # its PLAN.md must plan exactly the record in config.json (else it would be refused).
    pytest.importorskip("envpool")
    from experiments.fair import keep
    from experiments.fair.cli import build_parser

    kept = os.path.join(os.path.dirname(__file__), "..", "docs", "results", "fair-bipedal-5m")
    argv = [
        "--task", "BipedalWalker-v3", "--backend", "envpool",
        "--entries", "clip,cim_authors,kl,cim_adaptive", "--total-steps", "5000000",
        "--stage", "transfer", "--fresh-seeds", "200..219", "--seed-batch", "4",
        "--eval-episodes", "50", "--out", "/nonexistent/never",
    ]  # fmt: skip
    plan = fair_plan.make_plan(build_parser().parse_args(argv))
    keep.check_records(kept, plan.record, fair_plan.NOT_COMPARED)  # raises on a difference
    with open(os.path.join(kept, "config.json")) as f:
        assert json.load(f)["entries"] == plan.record["entries"]
