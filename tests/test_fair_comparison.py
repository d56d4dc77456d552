"""``python -m experiments.fair_comparison``: a tiny run of every stage, its resume, its
argument checks, and the report of synthetic rows whose numbers are known."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from cimppo_jax.analysis.stats import t_interval
from experiments import fair
from experiments.fair import plan as fair_plan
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
    assert record["grids"]["clip"] == {"field": "epsilon", "values": [0.1, 0.3]}
    assert record["num_updates"] == {"clip": 2, "cim_paper": 2}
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
    monkeypatch.setattr(
        stages, "_run_entry", lambda kind, config, seeds, field, *a: ran.append(field)
    )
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
    assert plan.record["grids"]["clip"] == {"field": "epsilon", "values": [0.1, 0.2]}


def test_a_transfer_source_must_hold_picks(tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit):
        fair.main([*TINY, "--out", str(out), "--transfer-from", str(tmp_path / "none")])
    assert "picks.json" in capsys.readouterr().err and not out.exists()


# --- the report of synthetic rows -------------------------------------------------------

UPDATES = 4  # 256 steps of 8 x 8
CLIP = {0.1: [500.0, 500.0], 0.3: [500.0, 500.0]}  # tied finals; 0.3 learns sooner
CIM = {0.1: [300.0, 340.0], 3.0: [600.0, 640.0]}
FRESH_CLIP = [500.0, 510.0, 490.0, 505.0, 495.0]
FRESH_CIM = [600.0, 615.0, 590.0, 610.0, 600.0]


def _rows(entry, field, finals, early=None, kernel="gaussian"):
    # Evaluations at updates 2 and 4 (steps 128, 256); approx_kl = 0.01 * update.
    rows = []
    for value, per_seed in finals.items():
        for seed, final in per_seed.items() if isinstance(per_seed, dict) else enumerate(per_seed):
            for u in range(1, UPDATES + 1):
                ev = ""
                if u == 2:
                    ev = (early or {}).get(value, final / 2)
                elif u == UPDATES:
                    ev = final
                rows.append(
                    {
                        "env": "inverted_pendulum",
                        "penalty": entry,
                        "kernel": kernel,
                        "seed": seed,
                        "update": u,
                        "step": 64 * u,
                        "approx_kl": 0.01 * u,
                        "eval_return": ev,
                        "sps": 1000.0,
                        "wall_time": 0.5 * u,
                        field: np.float32(value).item(),  # as a Brax grid logs it
                    }
                )
    return rows


def _write_rows(path, rows):
    path.mkdir(parents=True)
    with open(path / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def test_report_only_rebuilds_known_numbers(tmp_path, capsys):
    out = tmp_path / "synthetic"
    args = fair.build_parser().parse_args(
        [*TINY, "--total-steps", "256", "--grid-seeds", "0,1", "--out", str(out)]
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fair_plan, "GRIDS", {"clip": (0.1, 0.3), "cim_paper": (0.1, 3.0)})
        plan = fair.make_plan(args)
    fair.prepare_out(plan, resume=False, argv=[])
    _write_rows(out / "grid" / "clip", _rows("clip", "epsilon", CLIP, early={0.3: 450.0}))
    _write_rows(out / "grid" / "cim_paper", _rows("cim_paper", "alpha", CIM))
    picks = fair.write_picks(plan)
    # The finals of clip tie at 500: the area under the curve decides (0.3 learned sooner).
    assert picks["entries"]["clip"]["best"] == 0.3 and picks["entries"]["cim_paper"]["best"] == 3.0
    fresh_seeds = dict(zip(range(100, 105), FRESH_CLIP, strict=True))
    _write_rows(out / "fresh" / "clip", _rows("clip", "epsilon", {0.3: fresh_seeds}))
    cim_seeds = dict(zip(range(100, 105), FRESH_CIM, strict=True))
    _write_rows(out / "fresh" / "cim_paper", _rows("cim_paper", "alpha", {3.0: cim_seeds}))
    assert fair.main(["--out", str(out), "--report-only"]) == 0
    report = json.loads((out / "report.json").read_text())
    clip_pts = report["grid"]["clip"]["points"]
    # AUC per step over steps 128..256: (early + final) / 2.
    assert [p["auc_mean"] for p in clip_pts] == [375.0, 475.0]
    assert clip_pts[0]["approx_kl_mean"] == pytest.approx(0.025)
    cim_pts = report["grid"]["cim_paper"]["points"]
    assert cim_pts[1]["final_mean"] == 620.0
    assert cim_pts[1]["final_ci95"] == pytest.approx(list(t_interval([600.0, 640.0])))
    fresh = report["fresh"]["clip"]
    assert fresh["value"] == 0.3 and fresh["final_mean"] == pytest.approx(np.mean(FRESH_CLIP))
    assert fresh["final_ci95"] == pytest.approx(list(t_interval(FRESH_CLIP)))
    d = report["differences"]["cim_paper-clip"]
    diffs = np.subtract(FRESH_CIM, FRESH_CLIP)
    assert d["estimate"] == pytest.approx(diffs.mean())
    assert d["ci95"] == pytest.approx(list(t_interval(diffs)))
    assert d["decided"] and d["direction"] == "cim_paper > clip"
    verdict = report["verdict"]
    assert "The picks were clip epsilon=0.3, cim_paper alpha=3." in verdict
    assert "Differences from clip: cim_paper +103.0 [" in verdict
    assert ": decided, cim_paper > clip)." in verdict and d["outcome"] == "decided"
    assert (
        "At an equal tuning budget cim_paper beat Clip-PPO in final return on inverted_pendulum."
        in verdict
    )
    assert "cim_paper beat Clip-PPO in AUC per step on inverted_pendulum." in verdict
    assert report["rates"]["grid/clip"] == {
        "env_steps": 2 * 2 * 256,
        "wall_s": 2.0,
        "env_steps_per_s": 512.0,
        "median_chunk_sps": 1000.0,
    }
    # The area under the curve, paired too: each seed's is 0.75 of its final return here.
    a = report["auc_differences"]["cim_paper-clip"]
    assert a["estimate"] == pytest.approx(0.75 * diffs.mean())
    assert a["ci95"] == pytest.approx(list(t_interval(0.75 * diffs)))
    assert "In area under the evaluation curve per step: cim_paper +77.2 [" in verdict
    md = (out / "report.md").read_text()
    assert "| cim_paper - clip (paired t) | final return | +103.0 [" in md and verdict in md
    assert (out / "plots" / "sensitivity.png").stat().st_size > 0
    assert verdict in capsys.readouterr().out
    # The picks are written down once: rows changed afterwards do not change them.
    (out / "grid" / "clip" / "metrics.csv").unlink()
    assert fair.write_picks(plan) == picks


def test_an_unfinished_grid_picks_nothing(tmp_path):
    out = tmp_path / "short"
    args = fair.build_parser().parse_args([*TINY, "--total-steps", "256", "--out", str(out)])
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fair_plan, "GRIDS", {"clip": (0.1, 0.3), "cim_paper": (0.1, 3.0)})
        plan = fair.make_plan(args)
    fair.prepare_out(plan, resume=False, argv=[])
    _write_rows(out / "grid" / "clip", _rows("clip", "epsilon", CLIP))
    with pytest.raises(ValueError, match=r"the grid stage of \['clip', 'cim_paper'\] is not"):
        fair.write_picks(plan)  # clip: 2 of the 3 grid seeds; cim_paper: no rows
    assert not (out / "picks.json").exists()
    report = fair.write_report(str(out))
    assert "no point has been picked yet" in report["verdict"]


def test_eval_auc_is_a_mean_return_over_the_evaluated_steps():
    assert fair.eval_auc([100, 200, 400], [0.0, 100.0, 100.0]) == pytest.approx(250 / 3)
    assert fair.eval_auc([300], [7.0]) == 7.0
    assert np.isnan(fair.eval_auc([], []))
    assert fair.ALPHA_GRID == (0.01, 0.074, 0.55, 4.1, 30.0)
    assert len({len(v) for v in fair.GRIDS.values()}) == 1  # the same budget for every entry


def test_transfer_points_are_the_sources_best_and_written_once(tmp_path):
    src = tmp_path / "source"
    src.mkdir()
    ranking = [{"value": v} for v in (0.3, 0.1, 0.5, 0.2, 0.05)]
    picks = {"task": "hopper", "entries": {"clip": {"field": "epsilon", "ranking": ranking}}}
    (src / "picks.json").write_text(json.dumps(picks))
    out = tmp_path / "out"
    args = fair.build_parser().parse_args(
        [*TINY, "--entries", "clip", "--total-steps", "256", "--out", str(out)]
    )
    plan = fair.make_plan(args)
    fair.prepare_out(plan, resume=False, argv=[])
    transfer = fair.transfer_picks(plan, [str(src)])
    assert transfer == {"hopper": {"source": str(src), "entries": {"clip": [0.3, 0.1, 0.5]}}}
    assert fair.transfer_picks(plan, [str(src)], points=1)["hopper"]["entries"] == {"clip": [0.3]}
    fair.write_transfer_picks(plan, transfer)
    fair.write_transfer_picks(plan, transfer)  # the same points again: fine
    other = {"hopper": {"source": str(src), "entries": {"clip": [0.3, 0.1, 0.2]}}}
    with pytest.raises(ValueError, match="holds other transfer points: hopper.entries.clip"):
        fair.write_transfer_picks(plan, other)
    picks["entries"]["clip"]["field"] = "d_targ"
    (src / "picks.json").write_text(json.dumps(picks))
    with pytest.raises(ValueError, match="clip swept 'd_targ', here 'epsilon'"):
        fair.transfer_picks(plan, [str(src)])


def test_a_transfer_only_comparison_reports_the_sources_best_points(tmp_path, capsys):
    out = tmp_path / "transfer-only"
    args = fair.build_parser().parse_args([*TINY, "--total-steps", "256", "--out", str(out)])
    plan = fair.make_plan(args)
    fair.prepare_out(plan, resume=False, argv=[])
    points = {"clip": [0.3, 0.1, 0.2], "cim_paper": [4.1, 0.55, 30.0]}
    picks = {"src-task": {"source": "elsewhere", "entries": points}}
    fair.write_transfer_picks(plan, picks)
    seeds = range(100, 105)
    clip = {0.3: dict(zip(seeds, FRESH_CLIP, strict=True)), 0.1: dict.fromkeys(seeds, 520.0)}
    clip[0.2] = dict.fromkeys(seeds, 100.0)
    # CIM at the source's best (4.1) is worse than clip's; its second point is the best here.
    cim = {4.1: dict(zip(seeds, np.subtract(FRESH_CLIP, 50.0), strict=True))}
    cim |= {0.55: dict.fromkeys(seeds, 700.0), 30.0: dict.fromkeys(seeds, 0.0)}
    base = out / "transfer" / "src-task"
    _write_rows(base / "clip", _rows("clip", "epsilon", clip))
    _write_rows(base / "cim_paper", _rows("cim_paper", "alpha", cim))
    assert fair.main(["--out", str(out), "--report-only"]) == 0
    report = json.loads((out / "report.json").read_text())
    d = report["transfer_differences"]["src-task"]["final"]["cim_paper-clip"]
    assert d["estimate"] == pytest.approx(-50.0) and d["method"] == "paired t"
    assert d["decided"] and d["direction"] == "clip > cim_paper"  # the same -50 on each seed
    verdict = report["verdict"]
    assert "tuned over" not in verdict  # no grid ran here: nothing said about one
    assert "clip epsilon=0.3 500.0 [" in verdict and "cim_paper alpha=4.1 450.0 [" in verdict
    assert "The best of the 3 here" in verdict and "cim_paper alpha=0.55 700.0" in verdict
    assert "With src-task's settings Clip-PPO beat cim_paper in final return on" in verdict
    md = (out / "report.md").read_text()
    assert "## Grid" not in md and "| cim_paper - clip (paired t) | final return | -50.0 [" in md
    assert set(report["rates"]) == {"transfer/src-task/clip", "transfer/src-task/cim_paper"}
    assert (out / "plots" / "transfer_src-task.png").stat().st_size > 0
    assert (out / "plots" / "transfer_src-task_curves.png").stat().st_size > 0
    # Unfinished: a point with fewer updates than the run's is "running".
    rows = [
        r for r in _rows("clip", "epsilon", clip) if not (r["update"] == 4 and r["seed"] == 100)
    ]
    (base / "clip" / "metrics.csv").unlink()
    (base / "clip").rmdir()
    _write_rows(base / "clip", rows)
    report = fair.write_report(str(out))
    assert "is not finished" in report["verdict"]


# --- Gymnasium: one program per entry -----------------------------------------------------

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
    options = fair.run_options(e.config.num_updates)
    stages._run_entry("brax", e.config, [100], "alpha", (3e38,), run_dir, e.ids, options)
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
