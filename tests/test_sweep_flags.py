"""``python -m experiments.sweep``: flags generated from the configs, the size rule, and what
each flag resolves to in the config a cell runs with (no training; the output, resuming and
tracking: tests/test_sweep_out.py)."""

from __future__ import annotations

import dataclasses

import pytest
from flax import struct

from cimppo_jax.brax.presets import brax_config
from cimppo_jax.brax.trainer import TrainConfig
from cimppo_jax.gym.presets import make_config
from cimppo_jax.gym.trainer import GymTrainConfig
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.config import Hyperparams
from cimppo_jax.runs.configio import traced_fields
from cimppo_jax.sweep import spec as sweep_spec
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

    monkeypatch.setattr(sweep_spec, "TRACED", (*sweep.TRACED, (Extra, ("extra",))))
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


def _plan(*argv):
    args = sweep.parse_spec(list(argv))
    return args, _triple(sweep.plan(args))


def _triple(runs):
    # (cells, configs, config.json's records) of planned runs
    cells = [sweep.Cell(r.kind, r.env, r.penalty, r.kernel) for r in runs]
    return cells, [r.config for r in runs], sweep.records_of(runs)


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
