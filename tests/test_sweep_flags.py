"""``python -m experiments.sweep``: flags generated from the configs, the size rule, what is
validated before ``--out`` exists, and the resume check against config.json (no training)."""

from __future__ import annotations

import dataclasses
import json
import os

import pytest
from flax import struct

from cimppo_jax.brax.presets import brax_config
from cimppo_jax.brax.trainer import TrainConfig
from cimppo_jax.gym.presets import make_config
from cimppo_jax.gym.trainer import GymTrainConfig
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.config import Hyperparams
from cimppo_jax.runs.configio import config_from_dict, traced_fields
from experiments import sweep

TRACED = [(n, Hyperparams) for n in traced_fields(Hyperparams)] + [
    (n, PenaltyConfig) for n in traced_fields(PenaltyConfig)
]


def _options(parser):
    return {a.dest: a for a in parser._actions}


def test_every_traced_field_has_a_flag_defaulting_to_the_preset():
    actions = _options(sweep.build_parser())
    assert len(TRACED) >= 14
    for name, cls in TRACED:
        action = actions[name]
        assert action.option_strings == ["--" + name.replace("_", "-")]
        assert action.default is None, name
        assert f"{cls.__name__}.{name}" in action.help
    assert "Table III" in actions["alpha"].help  # the field's docstring line
    for static in ("kernel", "sigma_rule", "estimator", "squared"):
        assert static in actions


def test_help_groups_the_flags_common_ones_first():
    parser = sweep.build_parser()
    groups = {g.title: [a.dest for a in g._group_actions] for g in parser._action_groups}
    titles = [t for t, dests in groups.items() if dests]
    assert titles[:4] == ["options", "task, budget and seeds", "penalty", "output and tracking"]
    assert groups["options"] == ["help"]  # every flag sits in a named group
    assert groups["task, budget and seeds"][:4] == ["env", "seeds", "seed_offset", "total_steps"]
    assert groups["penalty"][:3] == ["penalty", "kernel", "cim_variant"]
    assert "alpha" in groups["penalty"] and "epsilon" in groups["penalty"]
    assert "actor_lr" in groups["PPO hyper-parameters (several values: a grid)"]
    assert "actor_widths" in groups["networks (one value each)"]
    assert groups["output and tracking"][:2] == ["out", "resume"]
    text = parser.format_help()
    assert len(parser.format_usage().splitlines()) <= 3
    assert "--penalty cim --kernel biweight" in text  # the design card, as an example


def test_a_field_added_later_gets_its_flag(monkeypatch):
    @struct.dataclass
    class Extra:
        """Made up.

        Attributes:
          new_rate: a rate that is new.
        """

        new_rate: float = 0.5
        mode: str = struct.field(pytree_node=False, default="x")

    monkeypatch.setattr(sweep.spec, "TRACED", (*sweep.TRACED, (Extra, ("extra",))))
    action = _options(sweep.build_parser())["new_rate"]
    assert action.option_strings == ["--new-rate"] and "a rate that is new" in action.help
    assert "mode" not in _options(sweep.build_parser())


@pytest.mark.parametrize(
    "env, cls", [("inverted_pendulum", TrainConfig), ("Pendulum-v1", GymTrainConfig)]
)
def test_every_flag_value_reaches_the_config_a_cell_runs_with(env, cls):
    values = {name: round(0.51 + 0.01 * i, 2) for i, (name, _) in enumerate(TRACED)}
    argv = ["--env", env, "--penalty", "kl", "--sigma-rule", "silverman", "--squared"]
    for name, v in values.items():
        argv += ["--" + name.replace("_", "-"), str(v)]
    args = sweep.parse_spec(argv)
    cells = sweep.make_cells(args)
    config = sweep.cell_config(args, cells[0])
    assert isinstance(config, cls)
    hp, pen = config.hparams, config.hparams.penalty
    for name, owner in TRACED:
        assert getattr(pen if owner is PenaltyConfig else hp, name) == values[name], name
    assert (pen.penalty, pen.sigma_rule, pen.squared) == ("kl", "silverman", True)
    # Not given: the preset's values.
    preset = _config(["--env", env, "--penalty", "kl"])
    if cls is TrainConfig:
        # The Brax presets' KL target and kernel (DEFAULT_BRAX_KERNEL).
        kl = PenaltyConfig(penalty="kl", kernel="biweight", d_targ=0.01)
        expected = brax_config(env, kl)
    else:
        expected = make_config("tuned", env, "kl")
    assert preset.hparams == expected.hparams


def _config(argv):
    args = sweep.parse_spec(argv)
    return sweep.cell_config(args, sweep.make_cells(args)[0])


def test_one_size_rule_for_both_backends():
    # Brax inverted_pendulum: 512 envs x 16 steps in 8 minibatches; Gymnasium paper
    # preset: 1 env x 32 steps in one full batch. The minibatch count is kept.
    c = _config(["--env", "inverted_pendulum", "--num-envs", "64"])
    assert (c.num_envs, c.unroll_length, c.ppo.num_minibatches) == (64, 16, 8)
    c = _config(["--env", "Pendulum-v1", "--preset", "paper", "--num-envs", "2"])
    assert (c.num_envs, c.unroll_length, c.ppo.num_minibatches) == (2, 32, 1)
    c = _config(
        [
            "--env",
            "Pendulum-v1",
            "--preset",
            "paper",
            "--unroll-length",
            "8",
            "--num-minibatches",
            "4",
            "--total-steps",
            "1",
        ]
    )
    assert (c.unroll_length, c.ppo.num_minibatches, c.total_steps) == (8, 4, 8)
    for env in ("inverted_pendulum", "Pendulum-v1"):
        with pytest.raises(ValueError, match=r"= 15 transitions do not split into \d+ minib"):
            _config(["--env", env, "--num-envs", "3", "--unroll-length", "5"])


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--alpha", "-1"], "alpha must be >= 0"),
        (["--gamma", "2"], "gamma must be < 1"),
        (["--num-envs", "3", "--unroll-length", "5"], "do not split into 8 minibatches (the pre"),
        (["--penalty", "ppo"], "unknown penalty 'ppo'; valid choices are"),
        (["--env", "Pendulum-v1", "--kernel", "box"], "unknown kernel 'box'"),
    ],
)
def test_user_errors_exit_2_before_out_is_created(tmp_path, capsys, flags, message):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as e:
        sweep.main(["--env", "inverted_pendulum", *flags, "--out", str(out), "--no-progress"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()[-1]) > 0
    assert not out.exists()


def _records(argv):
    args = sweep.parse_spec(argv)
    cells, configs, records = sweep.plan(args)
    return args, configs, records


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
    _, configs, records = _records(argv)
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
    json.dumps(records, allow_nan=False)


def test_resume_compares_resolved_configs_and_upgrades_an_older_record(tmp_path):
    argv = ["--env", "Pendulum-v1", "--penalty", "clip", "--preset", "paper"]
    out = tmp_path / "run"
    args, configs, records = _records(argv + ["--out", str(out)])
    assert sweep.prepare_out_dir(args, records, configs) == str(out)
    (out / "metrics.csv").write_text("")
    args, configs, records = _records(argv + ["--out", str(out), "--resume"])
    sweep.prepare_out_dir(args, records, configs)  # same configs: fine
    # An explicit flag equal to the preset's value is the same run.
    args, configs, records = _records(argv + ["--out", str(out), "--resume", "--alpha", "1"])
    sweep.prepare_out_dir(args, records, configs)
    args, configs, records = _records(argv + ["--out", str(out), "--resume", "--gamma", "0.5"])
    with pytest.raises(ValueError, match=r"config\.hparams\.gamma: was 0\.9, now 0\.5"):
        sweep.prepare_out_dir(args, records, configs)

    # A record written before configs were (flags then defaulted to Table III's numbers).
    legacy = {
        "args": {**args.comparable(), "gamma": None, "alpha": 1.0, "epsilon": 0.2},
        "command": "python -m experiments.sweep ...",
    }
    for k in ("actor_lr", "sigma_floor"):  # flags that did not exist then
        legacy["args"].pop(k)
    (out / "config.json").write_text(json.dumps(legacy))
    args, configs, records = _records(argv + ["--out", str(out), "--resume", "--alpha", "0.5"])
    with pytest.raises(ValueError, match=r"alpha: was 1\.0, now 0\.5"):
        sweep.prepare_out_dir(args, records, configs)
    args, configs, records = _records(argv + ["--out", str(out), "--resume"])
    sweep.prepare_out_dir(args, records, configs)
    upgraded = json.loads((out / "config.json").read_text())
    assert upgraded["command"] == legacy["command"] and upgraded["args"] == legacy["args"]
    assert [c["name"] for c in upgraded["cells"]] == ["Pendulum-v1_clip_triangular"]


def test_a_non_empty_out_needs_resume(tmp_path):
    (tmp_path / "x").write_text("")
    args, configs, records = _records(["--env", "Pendulum-v1", "--out", str(tmp_path)])
    with pytest.raises(FileExistsError, match="pass --resume"):
        sweep.prepare_out_dir(args, records, configs)
    args, configs, records = _records(
        ["--env", "Pendulum-v1", "--resume", "--out", str(tmp_path / "none")]
    )
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        sweep.prepare_out_dir(args, records, configs)


def _plan(*argv):
    args = sweep.parse_spec(list(argv))
    return args, sweep.plan(args)


def test_seed_is_the_first_seed():
    args = sweep.parse_spec(["--seed", "3", "--seeds", "2"])
    assert sweep.seeds_of(args) == [3, 4]


def test_cim_variants_label_their_runs_and_explicit_flags_override():
    _, (cells, configs, _) = _plan(
        "--env",
        "Pendulum-v1",
        "--penalty",
        "cim",
        "--cim-variant",
        "authors",
        "--total-steps",
        "4096",
    )
    assert cells == [("gym", "Pendulum-v1", "cim_authors", "gaussian")]
    pen = configs[0].hparams.penalty
    # The literal CIM-1 (issue 22); its bounded counterpart is `authors_gap`.
    assert (pen.penalty, pen.kernel, pen.squared, pen.alpha) == (
        "cim_quadratic",
        "gaussian",
        True,
        5.0,
    )
    _, (cells, configs, _) = _plan(
        "--env", "Pendulum-v1", "--penalty", "cim", "--cim-variant", "authors_gap",
        "--total-steps", "4096",
    )  # fmt: skip
    pen = configs[0].hparams.penalty
    assert cells == [("gym", "Pendulum-v1", "cim_authors_gap", "gaussian")]
    assert (pen.penalty, pen.kernel, pen.squared, pen.alpha) == ("cim", "gaussian", True, 5.0)
    _, (cells, configs, _) = _plan(
        "--env",
        "Pendulum-v1",
        "--penalty",
        "cim",
        "--cim-variant",
        "authors2",
        "--alpha",
        "0.5",
        "--total-steps",
        "4096",
    )
    pen = configs[0].hparams.penalty
    assert cells[0][2] == "cim_authors2" and (pen.penalty, pen.alpha) == ("cim_taylor", 0.5)
    _, (cells, configs, _) = _plan(
        "--env", "Pendulum-v1", "--penalty", "all", "--total-steps", "4096", "--no-squared"
    )
    assert [c[2] for c in cells] == ["clip", "kl", "cim"]  # the paper's variant by default
    assert configs[2].hparams.penalty.kernel == "triangular"  # the task's kernel
    assert configs[2].hparams.penalty.squared is False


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


def test_static_ppo_flags_set_the_config_and_name_a_bad_value():
    spec = sweep.parse_spec(
        ["--env", "Pendulum-v1", "--penalty", "clip", "--num-epochs", "3", "--max-grad-norm",
         "none", "--anneal-lr", "--no-normalize-advantages", "--actor-widths", "32", "16",
         "--max-episode-steps", "100"]
    )  # fmt: skip
    config = sweep.cell_config(spec, sweep.make_cells(spec)[0])
    ppo = config.ppo
    assert (ppo.num_epochs, ppo.max_grad_norm, ppo.anneal_lr) == (3, None, True)
    assert ppo.normalize_advantages is False and ppo.network.actor_widths == (32, 16)
    assert config.max_episode_steps == 100
    default = sweep.parse_spec(["--env", "Pendulum-v1", "--penalty", "clip"])
    base = sweep.cell_config(default, sweep.make_cells(default)[0])
    assert base.ppo.num_epochs != 3 and base.ppo.network.actor_widths != (32, 16)
    bad = sweep.parse_spec(["--env", "Pendulum-v1", "--penalty", "clip", "--num-epochs", "0"])
    with pytest.raises(ValueError, match=r"^--num-epochs 0: .*num_epochs"):
        sweep.cell_config(bad, sweep.make_cells(bad)[0])


def test_a_spec_built_in_code_round_trips_through_its_command_line():
    spec = sweep.SweepSpec(
        env=["Pendulum-v1"],
        penalty=["cim"],
        cim_variant="authors",
        seeds=3,
        seed_offset=7,
        squared=False,
        hparams={"alpha": [0.5, 5.0], "gamma": 0.9},
        static={"num_epochs": 2, "anneal_lr": False, "actor_widths": [8, 8]},
    )
    again = sweep.parse_spec(spec.to_argv())
    assert dataclasses.replace(again, argv=[]) == spec


def test_config_reruns_a_recorded_sweep_with_flags_on_top(tmp_path):
    out = tmp_path / "first"
    argv = ["--env", "Pendulum-v1", "--penalty", "clip", "--gamma", "0.8", "--num-epochs", "2"]
    spec = sweep.parse_spec([*argv, "--out", str(out)])
    _, configs, records = sweep.plan(spec)
    sweep.prepare_out_dir(spec, records, configs)
    again = sweep.parse_spec(["--config", str(out / "config.json"), "--seeds", "5"])
    assert again.hparams == {"gamma": 0.8} and again.static == {"num_epochs": 2}
    assert again.seeds == 5 and again.out is None  # --out is never taken from the record
    assert sweep.parse_spec(["--config", str(out), "--gamma", "0.7"]).hparams == {"gamma": 0.7}
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "config.json").write_text(json.dumps({"task": "x"}))
    with pytest.raises(ValueError, match="not a sweep's config.json"):
        sweep.parse_spec(["--config", str(tmp_path / "other")])


def test_backend_envpool_trains_the_gymnasium_tasks_fused(monkeypatch):
    pytest.importorskip("envpool")
    from cimppo_jax.envpool import EnvpoolTrainConfig
    from cimppo_jax.envpool import envs as envpool_envs

    spec = sweep.parse_spec(["--env", "Pendulum-v1", "--backend", "envpool", "--num-epochs", "2"])
    cells = sweep.make_cells(spec)
    assert {c.kind for c in cells} == {"envpool"}
    config = sweep.cell_config(spec, cells[0])
    host = sweep.cell_config(
        dataclasses.replace(spec, backend="auto"), cells[0]._replace(kind="gym")
    )
    assert isinstance(config, EnvpoolTrainConfig) and config.ppo == host.ppo
    assert (config.num_envs, config.total_steps, config.hparams) == (
        host.num_envs,
        host.total_steps,
        host.hparams,
    )
    with pytest.raises(ValueError, match=r"--backend envpool cannot train 'inverted_pendulum'"):
        sweep.make_cells(sweep.parse_spec(["--env", "inverted_pendulum", "--backend", "envpool"]))
    monkeypatch.setattr(envpool_envs, "envpool_available", lambda: False)
    with pytest.raises(ValueError, match=r"envpool.*not installed.*\[envpool\]"):
        sweep.cell_config(spec, cells[0])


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


def test_a_flag_that_names_no_budget_keeps_the_quick_one():
    from experiments.sweep.cli import QUICK_STEPS

    assert sweep.parse_spec([]).total_steps == QUICK_STEPS
    card = sweep.parse_spec(["--penalty", "cim", "--kernel", "biweight"])
    assert card.total_steps == QUICK_STEPS
    assert sweep.parse_spec(["--budget", "full"]).total_steps is None  # the presets'
    assert sweep.parse_spec(["--total-steps", "1000", "--budget", "full"]).total_steps == 1000
    # The headline CIM is the squared form, labelled cim; the paper's keeps its name.
    assert card.cim_variant == "squared"
    assert {c.penalty for c in sweep.make_cells(card)} == {"cim"}
    paper = sweep.parse_spec(["--penalty", "cim", "--cim-variant", "paper"])
    assert {c.penalty for c in sweep.make_cells(paper)} == {"cim_paper"}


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


def test_brax_cells_take_the_presets_kl_target_and_biweight():
    from cimppo_jax.brax.presets import KL_TARGET

    spec = sweep.parse_spec(["--penalty", "kl", "cim"])
    cells = sweep.make_cells(spec)
    assert {c.kernel for c in cells} == {"biweight"}  # DEFAULT_BRAX_KERNEL
    configs = [sweep.cell_config(spec, c) for c in cells]
    assert [c.hparams.penalty.d_targ for c in configs] == [KL_TARGET, KL_TARGET] == [0.01, 0.01]
    given = sweep.parse_spec(["--penalty", "kl", "--d-targ", "0.05"])
    (cell,) = sweep.make_cells(given)
    assert sweep.cell_config(given, cell).hparams.penalty.d_targ == 0.05  # a flag wins
    gym = sweep.parse_spec(["--env", "Pendulum-v1", "--penalty", "kl"])
    (cell,) = sweep.make_cells(gym)
    assert sweep.cell_config(gym, cell).hparams.penalty.d_targ == 0.1  # Table III's
