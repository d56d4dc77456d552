"""``python -m experiments.fair_comparison``: a tiny run of every stage, its resume, its
argument checks (the report of synthetic rows: tests/test_fair_report.py)."""

from __future__ import annotations

import csv
import json

import pytest

from experiments import fair
from experiments.fair import plan as fair_plan
from experiments.fair import record as fair_record
from experiments.fair import stages

# End to end (subprocesses, whole runs): CI runs them with `pytest -m slow`.
pytestmark = pytest.mark.slow

TINY = [
    "--task",
    "inverted_pendulum",
    "--entries",
    "clip,cim_paper",
    "--num-envs",
    "8",
    "--unroll-length",
    "8",
    "--num-minibatches",
    "2",
    "--num-eval-envs",
    "2",
    "--no-progress",
]
#: Two points per entry: 2 points x 1 grid seed and 2 fresh seeds are both 2 rows, so the
#: fresh stage reuses the grid stage's compiled program.
TINY_GRIDS = {"clip": (0.1, 0.3), "cim_paper": (0.1, 3.0)}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("fair") / "out"
    argv = [*TINY, "--total-steps", "128", "--grid-seeds", "0", "--fresh-seeds", "100,101"]
    argv += ["--out", str(out)]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fair_plan, "GRIDS", TINY_GRIDS)
        assert fair.main(argv) == 0
        yield out, argv, mp


def _csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_every_stage_runs_and_the_picks_come_first(tiny):
    out, _, _ = tiny
    record = json.loads((out / "config.json").read_text())
    assert record["layout"] == 2 and record["entries"] == ["clip", "cim_paper"]
    assert fair_record.swept(record, "clip") == ("epsilon", [0.1, 0.3])
    for entry in ("clip", "cim_paper"):  # each entry is the Run its grid stage trained
        run = fair_record.entry_run(record, entry)
        assert run.config.num_updates == 2 and list(run.seeds) == [0]
        assert run.record() == fair_record.run_record(record, entry)
    picks = json.loads((out / "picks.json").read_text())
    report = json.loads((out / "report.json").read_text())
    for entry, field in (("clip", "epsilon"), ("cim_paper", "alpha")):
        grid_rows = _csv(out / "grid" / entry / "metrics.csv")
        assert sorted({float(r[field]) for r in grid_rows}) == pytest.approx(TINY_GRIDS[entry])
        assert {r["penalty"] for r in grid_rows} == {entry}
        ranking = picks["entries"][entry]["ranking"]
        assert [p["value"] for p in ranking] == [
            p["value"] for p in fair.rank(report["grid"][entry]["points"])
        ]
        best = picks["entries"][entry]["best"]
        assert best == ranking[0]["value"] and best in TINY_GRIDS[entry]
        fresh = _csv(out / "fresh" / entry / "metrics.csv")
        assert {r["seed"] for r in fresh} == {"100", "101"}
        (value,) = {float(r[field]) for r in fresh}
        assert value == pytest.approx(best)
        assert report["fresh"][entry]["complete"] and len(report["fresh"][entry]["final"]) == 2
        assert report["rates"][f"grid/{entry}"]["env_steps"] == 2 * 128
    (d,) = report["differences"].values()
    assert d["method"] == "paired t" and d["seeds"] == 2
    assert "Differences from clip: cim_paper " in report["verdict"]
    assert "## Verdict" in (out / "report.md").read_text()
    for plot in ("sensitivity.png", "fresh_curves.png"):
        assert (out / "plots" / plot).stat().st_size > 0


def test_the_same_command_again_reruns_nothing(tiny, capsys):
    out, argv, _ = tiny
    before = {
        p: p.read_bytes() for p in out.rglob("metrics.csv")
    }  # grid and fresh rows of both entries
    assert len(before) == 4
    capsys.readouterr()
    assert fair.main(argv) == 0  # the same command: nothing to do but the report
    printed = capsys.readouterr().out
    assert printed.count("finished earlier, skipped") == 4
    assert {p: p.read_bytes() for p in out.rglob("metrics.csv")} == before


def test_other_settings_in_the_same_out_are_refused(tiny, capsys):
    out, argv, _ = tiny
    config = (out / "config.json").read_text()
    with pytest.raises(SystemExit):
        fair.main([*argv, "--grid-seeds", "0,1"])
    err = capsys.readouterr().err
    assert "holds another comparison: grid_seeds" in err and "choose another --out" in err
    assert (out / "config.json").read_text() == config


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--entries", "clip,ppo"], "invalid --entries 'clip,ppo'; valid choices are"),
        (["--task", "cartpole9"], "unknown env 'cartpole9'; valid choices are"),
        (["--fresh-seeds", "2..6"], "--fresh-seeds must be fresh: [2] are also --grid-seeds"),
        (["--grid-seeds", "0,0"], "invalid --grid-seeds '0,0': need distinct seeds"),
        (["--stage", "transfer"], "--stage transfer needs --transfer-from"),
        (["--total-steps", "0"], "--total-steps must be >= 1, got 0"),
        (["--resume"], "--resume: no comparison to continue in"),
        (["--transfer-points", "0"], "--transfer-points must be >= 1, got 0"),
        (["--grid", "ppo=0.1"], "invalid --grid 'ppo=0.1'; give ENTRY=V1,V2,... with ENTRY"),
        (["--grid", "clip=0.1,x"], "invalid --grid 'clip=0.1,x': the values must be numbers"),
        (["--grid", "clip=0.1,0.1"], "invalid --grid 'clip=0.1,0.1': need distinct finite"),
        (
            ["--grid", "clip=0.1,0.2", "--grid", "cim_paper=1"],
            "every entry needs the same number of points",
        ),
        (["--grid", "clip=-1,1", "--grid", "cim_paper=1,3"], "epsilon"),
    ],
)
def test_bad_arguments_fail_before_anything_is_written(tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    with pytest.raises(SystemExit):
        fair.main([*TINY, "--out", str(out), *extra])
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_entries_run_in_the_order_given_and_the_comparison_is_the_same(tmp_path, monkeypatch):
    ran = []
    monkeypatch.setattr(stages, "_run_entry", lambda run, run_dir: ran.append(next(iter(run.grid))))
    monkeypatch.setattr(stages, "run_complete", lambda *a: False)
    plans = []
    for order in ("cim_paper,clip", "clip,cim_paper"):
        args = fair.build_parser().parse_args([*TINY, "--entries", order, "--out", str(tmp_path)])
        plan = fair.make_plan(args)
        jobs = [(e.name, e, (0.1,), [0], str(tmp_path / e.name)) for e in plan.entries]
        fair.run_stage(plan, "grid", jobs, progress=False)
        plans.append(plan)
    assert ran == ["alpha", "epsilon", "epsilon", "alpha"]
    assert plans[0].record == plans[1].record  # one comparison, whatever the order


def test_grid_overrides_keep_the_same_count_and_are_recorded(tmp_path):
    argv = [*TINY, "--out", str(tmp_path), "--grid", "clip=0.1,0.2", "--grid", "cim_paper=1,3"]
    plan = fair.make_plan(fair.build_parser().parse_args(argv))
    assert [e.values for e in plan.entries] == [(0.1, 0.2), (1.0, 3.0)]
    assert fair_record.swept(plan.record, "clip") == ("epsilon", [0.1, 0.2])


def test_a_transfer_source_must_hold_picks(tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit):
        fair.main([*TINY, "--out", str(out), "--transfer-from", str(tmp_path / "none")])
    assert "picks.json" in capsys.readouterr().err and not out.exists()


# --- the report of synthetic rows -------------------------------------------------------

GYM_TINY = [
    "--task",
    "Pendulum-v1",
    "--entries",
    "clip",
    "--num-envs",
    "2",
    "--unroll-length",
    "8",
    "--num-minibatches",
    "2",
    "--eval-episodes",
    "1",
    "--total-steps",
    "32",
    "--grid-seeds",
    "0",
    "--fresh-seeds",
    "100,101",
    "--no-progress",
]


def test_a_gymnasium_entry_is_one_program_and_resumes_as_done(tmp_path, capsys):
    out = tmp_path / "gym"
    argv = [*GYM_TINY, "--out", str(out)]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fair_plan, "GRIDS", {"clip": (0.1, 0.3)})
        assert fair.main(argv) == 0
        rows = _csv(out / "grid" / "clip" / "metrics.csv")
        # 2 points x 1 seed x 2 updates (a chunk's rows point-major), one run (checkpoint).
        assert [(r["update"], float(r["epsilon"])) for r in rows] == [
            (u, e) for u in ("1", "2") for e in (0.1, 0.3)
        ]
        assert len(list((out / "grid" / "clip" / "checkpoints").iterdir())) == 1
        report = json.loads((out / "report.json").read_text())
        points = report["grid"]["clip"]["points"]
        assert [p["status"] for p in points] == ["complete", "complete"]
        assert all(len(p["final"]) == 1 for p in points)
        assert (
            report["fresh"]["clip"]["complete"] and report["rates"]["grid/clip"]["env_steps"] == 64
        )
        before = {p: p.read_bytes() for p in out.rglob("metrics.csv")}
        capsys.readouterr()
        assert fair.main(argv) == 0  # finished: nothing runs again
        assert capsys.readouterr().out.count("finished earlier, skipped") == 2
        assert {p: p.read_bytes() for p in out.rglob("metrics.csv")} == before


# --- a point that diverges ----------------------------------------------------------------

#: alpha = 3e38 (near float32's largest) makes the CIM objective overflow at once.
DIVERGING = {"cim_paper": (0.1, 3e38)}


@pytest.fixture(scope="module")
def diverged(tmp_path_factory):
    out = tmp_path_factory.mktemp("diverge") / "out"
    argv = [*TINY, "--entries", "cim_paper", "--total-steps", "128", "--grid-seeds", "0"]
    argv += ["--fresh-seeds", "100", "--out", str(out)]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fair_plan, "GRIDS", DIVERGING)
        assert fair.main(argv) == 0
        yield out, argv


def test_a_diverging_point_is_rerun_alone_recorded_and_ranked_last(diverged, capsys):
    out, argv = diverged
    entry = out / "grid" / "cim_paper"
    split = json.loads((entry / fair.SPLIT_FILE).read_text())
    assert split["values"] == [0.1, 3e38] and "non-finite" in split["reason"]
    good, bad = (entry / "points" / "alpha=0.1", entry / "points" / "alpha=3e+38")
    assert {r["update"] for r in _csv(good / "metrics.csv")} == {"1", "2"}
    assert not (good / fair.DIVERGED_FILE).exists()
    record = json.loads((bad / fair.DIVERGED_FILE).read_text())
    assert 1 <= record["update"] <= 2 and record["updates_done"] == record["update"] - 1
    bad_rows = _csv(bad / "metrics.csv") if (bad / "metrics.csv").exists() else []
    assert len(bad_rows) == record["updates_done"]  # its rows stop where it stopped
    picks = json.loads((out / "picks.json").read_text())["entries"]["cim_paper"]
    assert picks["best"] == 0.1
    assert [(p["value"], p["diverged"]) for p in picks["ranking"]] == [
        (0.1, None),
        (3e38, record["update"]),
    ]
    report = json.loads((out / "report.json").read_text())
    points = report["grid"]["cim_paper"]["points"]
    assert [p["status"] for p in points] == ["complete", "diverged"]
    assert points[1]["final"] == {} and points[1]["diverged"]["update"] == record["update"]
    assert f"cim_paper alpha=3e+38 (update {record['update']})" in report["verdict"]
    assert "| 3e+38 | 0 | diverged | n/a |" in (out / "report.md").read_text()
    assert report["fresh"]["cim_paper"]["complete"]  # the fresh stage ran the pick
    # The same command again: every point is done (one complete, one diverged).
    before = {p: p.read_bytes() for p in out.rglob("*.csv")}
    capsys.readouterr()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fair_plan, "GRIDS", DIVERGING)
        assert fair.main(argv) == 0
    assert capsys.readouterr().out.count("finished earlier, skipped") == 2
    assert {p: p.read_bytes() for p in out.rglob("*.csv")} == before


def test_a_one_point_run_that_diverges_is_recorded_where_it_is(diverged, tmp_path):
    # After the module's run, so that the one-row program is compiled already.
    args = fair.build_parser().parse_args(
        [*TINY, "--entries", "cim_paper", "--total-steps", "128", "--out", str(tmp_path / "x")]
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fair_plan, "GRIDS", DIVERGING)
        plan = fair.make_plan(args)
    e = plan.entry("cim_paper")
    run_dir = str(tmp_path / "fresh")
    stages._run_entry(fair.entry_run(plan, e, (3e38,), [100]), run_dir)
    assert not fair.is_split(run_dir)  # nothing to split: the point itself is recorded
    assert fair.diverged_points(run_dir, "alpha", [3e38])[0]["update"] >= 1
    assert fair.run_complete(run_dir, "alpha", [3e38], [100], e.config.num_updates)


def test_both_entry_points_run_the_same_command():
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    helps = [
        subprocess.run(
            [sys.executable, "-m", module, "--help"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        for module in ("experiments.fair_comparison", "experiments.fair")
    ]
    assert helps[0] == helps[1] and helps[0].startswith("usage: python -m experiments.fair_")
