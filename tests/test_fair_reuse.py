"""``--reuse-grid ENTRY=DIR``: a wider grid runs only the points an earlier comparison with
the same settings did not finish, and refuses one with other settings before writing."""

from __future__ import annotations

import csv
import json

import pytest
from test_fair_comparison import TINY as COMPARISON_TINY

from experiments import fair
from experiments.fair import plan as fair_plan
from experiments.fair.reuse import parse_reuse

# test_fair_comparison's tiny Brax comparison, clip alone, its grid stage only.
TINY = [*COMPARISON_TINY, "--total-steps", "128", "--grid-seeds", "0", "--stage", "grid"]
TINY[TINY.index("--entries") + 1] = "clip"


def _csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_parse_reuse_names_the_bad_value(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    assert parse_reuse([f"clip={tmp_path}"], ["clip"]) == {"clip": str(tmp_path)}
    with pytest.raises(ValueError, match=r"invalid --reuse-grid 'kl=.*ENTRY one of \['clip'\]"):
        parse_reuse([f"kl={tmp_path}"], ["clip"])
    with pytest.raises(ValueError, match="config.json does not exist"):
        parse_reuse([f"clip={tmp_path / 'none'}"], ["clip"])
    with pytest.raises(ValueError, match="clip is given twice"):
        parse_reuse([f"clip={tmp_path}"] * 2, ["clip"])


@pytest.mark.slow
def test_a_wider_grid_runs_only_its_new_points(tmp_path, capsys):
    first, second = tmp_path / "first", tmp_path / "second"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fair_plan, "GRIDS", {"clip": (0.1, 0.3)})
        assert fair.main([*TINY, "--out", str(first)]) == 0
        # Other settings: refused in one line, before anything is written.
        other = [*TINY, "--unroll-length", "16", "--grid", "clip=0.1,0.3,0.5"]
        with pytest.raises(SystemExit):
            fair.main([*other, "--reuse-grid", f"clip={first}", "--out", str(second)])
        assert "another setting there" in capsys.readouterr().err and not second.exists()
        capsys.readouterr()
        argv = [*TINY, "--grid", "clip=0.1,0.3,0.5", "--reuse-grid", f"clip={first}"]
        assert fair.main([*argv, "--out", str(second)]) == 0
    out = capsys.readouterr().out
    assert "points [0.1, 0.3] reused" in out
    entry = second / "grid" / "clip"
    split = json.loads((entry / "split.json").read_text())
    assert split["values"] == [0.1, 0.3, 0.5] and "reused" in split["reason"]
    earlier = _csv(first / "grid" / "clip" / "metrics.csv")
    for value in (0.1, 0.3):  # copied row for row
        want = [r for r in earlier if float(r["epsilon"]) == pytest.approx(value)]
        assert _csv(entry / "points" / f"epsilon={value:g}" / "metrics.csv") == want
        assert not (entry / "points" / f"epsilon={value:g}" / "checkpoints").exists()
    new = entry / "points" / "epsilon=0.5"
    assert (new / "checkpoints").exists()  # trained here
    assert {float(r["epsilon"]) for r in _csv(new / "metrics.csv")} == {0.5}
    picks = json.loads((second / "picks.json").read_text())["entries"]["clip"]
    assert sorted(p["value"] for p in picks["ranking"]) == [0.1, 0.3, 0.5]
    record = json.loads((second / "config.json").read_text())
    assert record["reused_grid"] == {"clip": str(first)}
