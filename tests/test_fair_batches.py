"""``--seed-batch N``: the fresh stage runs its seeds N at a time, each batch a run directory
of its own; the report reads them as one stage, and a rerun continues, batch by batch."""

from __future__ import annotations

import json

import pytest
from test_fair_reuse import TINY

from experiments import fair
from experiments.fair import plan as fair_plan
from experiments.fair.rows import seed_batches, stage_rows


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
    monkeypatch.setattr(
        stages, "_run_entry", lambda kind, cfg, seeds, f, v, d, ids, o: calls.append((d, seeds))
    )
    config = SimpleNamespace(num_updates=2, steps_per_update=8)
    entries = [SimpleNamespace(name=n, field="x", config=config, ids={}) for n in ("clip", "kl")]
    plan = SimpleNamespace(run_order=["kl", "clip"], seed_batch=2, kind="gym")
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
