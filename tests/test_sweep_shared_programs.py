"""The sweep trains a Brax task's penalties as one switched penalty: one program, compiled
once, in which each run trains exactly what it trained alone."""

from __future__ import annotations

import dataclasses
import importlib
import json

import jax
import pytest

from cimppo_jax import get_penalty
from cimppo_jax.penalties.switch import member_name
from experiments import sweep

plan_module = importlib.import_module("cimppo_jax.sweep.plan")


def _plan(*argv):
    runs = sweep.plan(sweep.parse_spec(list(argv)))
    cells = [sweep.Cell(r.kind, r.env, r.penalty, r.kernel) for r in runs]
    return cells, [r.config for r in runs], sweep.records_of(runs)


def _traced(pen):
    return {f.name: getattr(pen, f.name) for f in dataclasses.fields(pen) if f.name != "member"}


def test_the_main_jobs_penalties_share_one_program_and_keep_their_own_settings():
    cells, shared, records = _plan()
    _, alone, _ = _plan("--separate-programs")
    assert [c.penalty for c in cells] == ["clip", "kl", "cim"]
    assert len({jax.tree.structure(c) for c in shared}) == 1  # one program
    assert len({jax.tree.structure(c) for c in alone}) == 3
    for k, (one, own) in enumerate(zip(shared, alone, strict=True)):
        pen, mine = one.hparams.penalty, own.hparams.penalty
        assert (pen.penalty, pen.member) == ("clip+kl+cim", float(k))
        assert member_name(pen) == mine.penalty == cells[k].penalty
        # every number the member reads is its own, and every static field it reads
        for field in get_penalty(mine.penalty).fields:
            assert getattr(pen, field) == getattr(mine, field), (mine.penalty, field)
        # the rest of the run is unchanged
        assert dataclasses.replace(one, hparams=own.hparams) == own
    cim = shared[2].hparams.penalty
    assert (cim.kernel, cim.squared) == ("biweight", True)
    assert records[1]["config"]["hparams"]["penalty"]["member"] == 1.0


@pytest.mark.parametrize(
    "argv",
    [
        ("--penalty", "clip", "cim", "--kernel", "gaussian", "biweight"),  # cim twice
        ("--penalty", "kl"),  # one penalty: nothing to share
        ("--penalty", "kl", "cim_adaptive"),  # they adapt on two statistics: one column each
        # the authors' CIM-1 reads no kernel, but its cell's is gaussian and clip's biweight
        ("--penalty", "clip", "cim", "--cim-variant", "authors"),
        ("--env", "Pendulum-v1", "--penalty", "clip", "kl", "--total-steps", "4096"),  # host
    ],
)
def test_nothing_is_switched_where_no_program_would_be_shared(argv):
    _, shared, _ = _plan(*argv)
    _, alone, _ = _plan(*argv, "--separate-programs")
    assert shared == alone


def test_members_that_read_one_static_field_differently_stay_apart():
    """Two members that both read a static field must agree on it; a field only one of
    them reads is that member's."""
    cells = [sweep.Cell("brax", "inverted_pendulum", p, "biweight") for p in ("clip", "cim")]
    spec = sweep.parse_spec(["--penalty", "clip", "cim"])
    configs = [sweep.cell_config(spec, c) for c in cells]
    # Give both the same static field read by each with different values: a clash.
    from cimppo_jax.penalties import Penalty, get_penalty, register_penalty, unregister_penalty

    base = get_penalty("clip")
    register_penalty(
        Penalty("clip_k", base.objective, fields=("epsilon", "kernel"), summary="test")
    )
    try:
        configs[0] = plan_module._replace_at(
            configs[0], ("hparams", "penalty"), {"penalty": "clip_k", "kernel": "gaussian"}
        )
        assert plan_module.share_programs(cells, configs) == configs
        configs[0] = plan_module._replace_at(
            configs[0], ("hparams", "penalty"), {"kernel": "biweight"}
        )
        out = plan_module.share_programs(cells, configs)
        assert out[0].hparams.penalty.penalty == "clip_k+cim"
    finally:
        unregister_penalty("clip_k")


def test_the_main_job_timer_interleaves_variants_and_records_every_try(tmp_path, monkeypatch):
    """``experiments.main_job_time`` runs the variants try by try (side by side) and keeps
    every try's wall, CPU and per-seed finals; a bad count is refused before anything runs."""
    from experiments import main_job_time

    calls = []

    def fake(flags, work):
        calls.append(flags)
        return {"wall_s": 1.0 + len(calls), "cpu_s": 2.0, "finals": {"clip": [900.0, 1000.0]}}

    monkeypatch.setattr(main_job_time, "one_try", fake)
    out = tmp_path / "t"
    argv = ["--tries", "2", "--variant=", "--variant=--separate-programs", "--out", str(out)]
    assert main_job_time.main(argv) == 0
    assert calls == [[], ["--separate-programs"]] * 2
    record = json.loads((out / "main_job_time.json").read_text())
    assert [r["wall_s"] for r in record["results"][""]] == [2.0, 4.0]
    with pytest.raises(SystemExit):
        main_job_time.main(["--tries", "0", "--out", str(tmp_path / "u")])
    assert not (tmp_path / "u").exists()
