"""The sweep's output: the record of the resolved configs, resuming, one-line errors before
--out exists, the resume command, tracking and the stall flags."""

from __future__ import annotations

import dataclasses
import json
import os

import pytest

from cimppo_jax.brax.trainer import TrainConfig
from cimppo_jax.gym.trainer import GymTrainConfig
from cimppo_jax.runs.configio import config_from_dict
from cimppo_jax.sweep.run import Run
from experiments import sweep


def _records(argv):
    args = sweep.parse_spec(argv)
    runs = sweep.plan(args)
    return args, runs, sweep.records_of(runs)


def test_records_hold_the_resolved_config_of_every_cell():
    argv = [
        "--env",
        "inverted_pendulum",
        "Pendulum-v1",
        "--penalty",
        "clip",
        "cim",
        "--kernel",
        "gaussian",
        "biweight",
        "--ent-coef",
        "0.01",
    ]
    _, runs, records = _records(argv)
    configs = [r.config for r in runs]
    assert [r["name"] for r in records] == [
        "inverted_pendulum_clip_gaussian",
        "inverted_pendulum_cim_gaussian",
        "inverted_pendulum_cim_biweight",
        "Pendulum-v1_clip_gaussian",
        "Pendulum-v1_cim_gaussian",
        "Pendulum-v1_cim_biweight",
    ]
    classes = {"brax": TrainConfig, "gym": GymTrainConfig}
    for record, config in zip(records, configs, strict=True):
        assert config_from_dict(classes[record["kind"]], record["config"]) == config
        assert record["config"]["hparams"]["ent_coef"] == 0.01
        assert record["seeds"] == [0, 1] and record["options"]["chunk_updates"] >= 1
        # config.json is the list of Runs: a record rebuilds the run it was written from.
        again = Run.from_record(record)
        assert again.config == config and again.record() == record
    json.dumps(records, allow_nan=False)
    grid = sweep.records_of(sweep.plan(sweep.parse_spec([*argv[:5], "--alpha", "0.5", "2"])))
    assert Run.from_record(grid[-1]).grid == {"alpha": (0.5, 2.0)}


def test_resume_compares_resolved_configs_and_upgrades_an_older_record(tmp_path):
    argv = ["--env", "Pendulum-v1", "--penalty", "clip", "--preset", "paper"]
    out = tmp_path / "run"
    args, runs, records = _records(argv + ["--out", str(out)])
    assert sweep.prepare_out_dir(args, runs) == str(out)
    (out / "metrics.csv").write_text("")
    args, runs, records = _records(argv + ["--out", str(out), "--resume"])
    sweep.prepare_out_dir(args, runs)  # same configs: fine
    # An explicit flag equal to the preset's value is the same run.
    args, runs, records = _records(argv + ["--out", str(out), "--resume", "--alpha", "1"])
    sweep.prepare_out_dir(args, runs)
    args, runs, records = _records(argv + ["--out", str(out), "--resume", "--gamma", "0.5"])
    with pytest.raises(ValueError, match=r"config\.hparams\.gamma: was 0\.9, now 0\.5"):
        sweep.prepare_out_dir(args, runs)

    # A record written before configs were (flags then defaulted to Table III's numbers).
    legacy = {
        "args": {**args.comparable(), "gamma": None, "alpha": 1.0, "epsilon": 0.2},
        "command": "python -m experiments.sweep ...",
    }
    for k in ("actor_lr", "sigma_floor"):  # flags that did not exist then
        legacy["args"].pop(k)
    (out / "config.json").write_text(json.dumps(legacy))
    args, runs, records = _records(argv + ["--out", str(out), "--resume", "--alpha", "0.5"])
    with pytest.raises(ValueError, match=r"alpha: was 1\.0, now 0\.5"):
        sweep.prepare_out_dir(args, runs)
    args, runs, records = _records(argv + ["--out", str(out), "--resume"])
    sweep.prepare_out_dir(args, runs)
    upgraded = json.loads((out / "config.json").read_text())
    assert upgraded["command"] == legacy["command"] and upgraded["args"] == legacy["args"]
    assert [c["name"] for c in upgraded["cells"]] == ["Pendulum-v1_clip_triangular"]


def test_a_non_empty_out_needs_resume(tmp_path):
    (tmp_path / "x").write_text("")
    args, runs, records = _records(["--env", "Pendulum-v1", "--out", str(tmp_path)])
    with pytest.raises(FileExistsError, match="pass --resume"):
        sweep.prepare_out_dir(args, runs)
    args, runs, records = _records(
        ["--env", "Pendulum-v1", "--resume", "--out", str(tmp_path / "none")]
    )
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        sweep.prepare_out_dir(args, runs)


def test_devices_are_checked_before_anything_is_written(tmp_path):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as stop:
        sweep.main(["--env", "inverted_pendulum", "--devices", "7", "--out", str(out)])
    assert stop.value.code == 2 and not out.exists()


def test_the_resume_command_names_out_once():
    argv = ["--env", "Pendulum-v1", "--out", "D", "--resume"]
    assert sweep.resume_command(argv, "D") == (
        "python -m experiments.sweep --env Pendulum-v1 --resume --out D"
    )
    assert sweep.resume_command(["--out=E"], "E") == "python -m experiments.sweep --resume --out E"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--env", "CartPole-v1"], "needs a 1-D Box action space, got Discrete(2)"),
        (["--env", "inverted_pendulum", "--num-envs", "0"], "--num-envs 0"),
        (["--env", "Pendulum-v1", "--unroll-length", "0"], "--unroll-length 0"),
        (["--env", "Pendulum-v1", "--eval-every", "-1"], "eval_every must be an int >= 0"),
    ],
)
def test_bad_input_is_one_line_before_out_exists(tmp_path, capsys, argv, message):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as stop:
        sweep.main([*argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and message in err and "Traceback" not in err
    assert not out.exists()


def test_an_out_below_a_file_is_one_line(tmp_path, capsys):
    (tmp_path / "afile").write_text("")
    with pytest.raises(SystemExit) as stop:
        sweep.main(["--env", "Pendulum-v1", "--out", str(tmp_path / "afile" / "sub")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "Not a directory" in err and "Traceback" not in err


def test_gym_targets_check_refuses_a_missing_root(tmp_path, capsys):
    from experiments import gym_targets

    root = tmp_path / "nonexist"
    with pytest.raises(SystemExit) as stop:
        gym_targets.main(["--check", "--root", str(root)])
    assert stop.value.code == 2 and "no such directory" in capsys.readouterr().err
    assert not root.exists()


def test_config_reruns_a_recorded_sweep_with_flags_on_top(tmp_path):
    out = tmp_path / "first"
    argv = ["--env", "Pendulum-v1", "--penalty", "clip", "--gamma", "0.8", "--num-epochs", "2"]
    spec = sweep.parse_spec([*argv, "--out", str(out)])
    sweep.prepare_out_dir(spec, sweep.plan(spec))
    again = sweep.parse_spec(["--config", str(out / "config.json"), "--seeds", "5"])
    assert again.hparams == {"gamma": 0.8} and again.static == {"num_epochs": 2}
    assert again.seeds == 5 and again.out is None  # --out is never taken from the record
    assert sweep.parse_spec(["--config", str(out), "--gamma", "0.7"]).hparams == {"gamma": 0.7}
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "config.json").write_text(json.dumps({"task": "x"}))
    with pytest.raises(ValueError, match="not a sweep's config.json"):
        sweep.parse_spec(["--config", str(tmp_path / "other")])


def test_track_takes_an_optional_project_and_the_wandb_flags_need_it(tmp_path, capsys):
    base = ["--env", "Pendulum-v1", "--penalty", "clip"]
    old = sweep.parse_spec([*base, "--track", "proj"])  # as before: --track PROJECT
    assert (old.track, old.wandb_project, old.wandb_entity) == (True, "proj", None)
    new = sweep.parse_spec([*base, "--track", "--wandb-project", "p", "--wandb-entity", "me"])
    assert (new.track, new.wandb_project, new.wandb_entity) == (True, "p", "me")
    assert sweep.parse_spec([*base, "--track"]).wandb_project is None
    assert not sweep.parse_spec(base).track
    # run-only: a resume may add or drop tracking, config.json's args do not hold it
    assert not {"track", "wandb_project", "wandb_entity"} & set(new.comparable())
    assert sweep.parse_spec(new.to_argv()).wandb_entity == "me"
    assert sweep.SweepSpec(track="x").wandb_project == "x"  # scripts that passed a project
    for flags, message in [
        (["--wandb-project", "p"], "--wandb-project needs --track"),
        (["--wandb-entity", "me"], "--wandb-entity needs --track"),
        (["--track", "a", "--wandb-project", "b"], "--track a and --wandb-project b name two"),
        (["--wandb-proj", "p"], "unrecognized arguments: --wandb-proj"),  # no abbreviations
    ]:
        out = tmp_path / "never"
        with pytest.raises(SystemExit) as stop:
            sweep.main([*base, *flags, "--out", str(out)])
        err = capsys.readouterr().err
        assert stop.value.code == 2 and message in err and "Traceback" not in err
        assert not out.exists()


def test_track_of_gives_each_cell_its_group_and_resumable_ids(tmp_path):
    spec = sweep.parse_spec(["--env", "Pendulum-v1", "--penalty", "clip", "--track", "--out", "x"])
    (tmp_path / "config.json").write_text(json.dumps({"created": "2026-01-01T00:00:00"}))
    (cell,) = sweep.make_cells(spec)
    track = sweep.track_of(spec, cell, tmp_path)
    assert track["group"] == track["name"] == cell.name and track["resume"] is False
    assert track["project"] in ("cimppo-jax", os.environ.get("WANDB_PROJECT"))
    resumed = dataclasses.replace(spec, resume=True)
    again = sweep.track_of(resumed, cell, tmp_path)
    assert again["id_base"] == track["id_base"] and again["resume"] is True
    (tmp_path / "config.json").write_text(json.dumps({"created": "2026-01-02T00:00:00"}))
    assert sweep.track_of(spec, cell, tmp_path)["id_base"] != track["id_base"]  # a new sweep


def test_the_stall_flags_reach_the_run_and_never_block_a_resume(tmp_path, capsys):
    spec = sweep.parse_spec(["--env", "Pendulum-v1", "--stall-timeout", "off"])
    assert spec.stall_timeout is None and spec.stall_factor == 10
    options = sweep.run_options(spec, 100)
    assert options.stall_timeout is None and options.stall_factor == 10
    spec = sweep.parse_spec(["--stall-timeout", "60", "--stall-factor", "4"])
    options = sweep.run_options(spec, 100)
    assert (options.stall_timeout, options.stall_factor) == (60, 4)
    # not among what a resume compares: a stalled run resumes under another timeout
    assert "stall_timeout" not in spec.comparable() and "stall_factor" not in spec.comparable()
    cell = sweep.make_cells(spec)[0]
    record = sweep.cell_record(spec, cell, sweep.cell_config(spec, cell))
    assert "stall_timeout" not in record["options"] and "stall_factor" not in record["options"]
    # a spec built in code renders "off" as the flag's word
    coded = sweep.SweepSpec(env=["Pendulum-v1"], stall_timeout=None)
    argv = coded.to_argv()
    assert argv[argv.index("--stall-timeout") + 1] == "off"
    assert sweep.parse_spec(coded.to_argv()).stall_timeout is None
    with pytest.raises(ValueError, match=r"stall factor must be a number >= 1, got 0"):
        sweep.SweepSpec(stall_factor=0)
    for bad in (["--stall-timeout", "-3"], ["--stall-timeout", "later"]):
        with pytest.raises(SystemExit):
            sweep.main([*bad, "--out", str(tmp_path / "never")])
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert f"got '{bad[1]}'" in err and "'off'" in err
    assert not (tmp_path / "never").exists()
