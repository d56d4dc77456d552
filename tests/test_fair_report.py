"""The fair comparison's report from synthetic rows whose numbers are known: the picks, the
differences, the transfer's points, ``--report-only`` (no training)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from test_fair_comparison import TINY

from cimppo_jax.analysis.stats import t_interval
from experiments import fair
from experiments.fair import plan as fair_plan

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
