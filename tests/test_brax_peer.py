"""Our Clip-PPO against Brax's PPO trainer (experiments/brax_peer.py): the settings map one to
one, the comparison's tests decide as they say, and (slow) a tiny run of both writes its
report and continues without training again."""

from __future__ import annotations

import dataclasses
import json

import pytest

from experiments import brax_peer

pytest.importorskip("mujoco_playground")


@pytest.fixture(scope="module")
def config():
    # The planner's config without its pre-flight check (12 s of building the env here).
    from cimppo_jax.sweep import SweepSpec, cell_config, make_cells

    spec = SweepSpec(env=["CartpoleSwingup"], penalty=["clip"], seeds=2, total_steps=10_000_000)
    (cell,) = make_cells(spec)
    return cell_config(spec, cell)


def test_brax_gets_our_settings_and_trains_as_many_updates(config):
    c, ppo, hp = config, config.ppo, config.hparams
    a = brax_peer.brax_arguments(c, seed=7)
    assert a["batch_size"] * a["num_minibatches"] == c.num_envs  # one unroll per update
    assert (a["num_envs"], a["unroll_length"], a["num_updates_per_batch"]) == (
        c.num_envs,
        c.unroll_length,
        ppo.num_epochs,
    )
    assert (a["learning_rate"], a["discounting"], a["entropy_cost"], a["reward_scaling"]) == (
        hp.actor_lr,
        hp.gamma,
        hp.ent_coef,
        hp.reward_scale,
    )
    assert a["clipping_epsilon"] == hp.penalty.epsilon and a["max_grad_norm"] == ppo.max_grad_norm
    assert a["num_timesteps"] == c.num_updates * c.steps_per_update
    # Brax's epochs between evaluations divide the updates exactly: no update more or less.
    training_steps = a["num_timesteps"] // (c.num_envs * c.unroll_length * c.action_repeat)
    assert training_steps == c.num_updates and training_steps % (a["num_evals"] - 1) == 0
    assert a["deterministic_eval"] and a["num_eval_envs"] == c.num_eval_episodes and a["seed"] == 7


def test_a_setting_brax_cannot_take_is_refused(config):
    hp = dataclasses.replace(config.hparams, critic_lr=config.hparams.actor_lr / 2)
    with pytest.raises(ValueError, match="one learning rate"):
        brax_peer.brax_arguments(dataclasses.replace(config, hparams=hp), 0)


def test_not_worse_is_decided_by_the_one_sided_paired_test():
    brax = {0: 800.0, 1: 820.0, 2: 790.0, 3: 810.0, 4: 805.0}
    close = brax_peer.compare({s: v - 5 + s for s, v in brax.items()}, brax, margin=50)
    assert close["non_inferiority"]["not_worse"] and close["seeds"] == [0, 1, 2, 3, 4]
    worse = brax_peer.compare({s: v - 200 + s for s, v in brax.items()}, brax, margin=50)
    assert not worse["non_inferiority"]["not_worse"] and worse["difference"]["decided"]
    assert worse["difference"]["estimate"] == pytest.approx(-198.0)


def test_our_finals_are_each_seeds_last_evaluation(tmp_path):
    (tmp_path / "metrics.csv").write_text(
        "env,penalty,kernel,seed,update,eval_return\n"
        "e,clip,k,0,5,100\ne,clip,k,1,5,110\ne,clip,k,0,6,\ne,clip,k,0,10,300\ne,clip,k,1,10,310\n"
    )
    assert brax_peer.our_finals(tmp_path) == {0: 300.0, 1: 310.0}


@pytest.mark.slow
def test_a_tiny_comparison_writes_its_report_and_continues(tmp_path, capsys):
    out = tmp_path / "peer"
    argv = ["--env", "CartpoleSwingup", "--total-steps", "15360", "--seeds", "2", "--out", str(out)]
    assert brax_peer.main(argv) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["seeds"] == [0, 1] and len(report["ours"]) == len(report["brax"]) == 2
    first = json.loads((out / "brax" / "seed=0.json").read_text())
    assert [s for s, _ in first["evals"]][-1] == 15360  # two updates of 256 x 30
    capsys.readouterr()
    assert brax_peer.main(argv) == 0  # everything finished: nothing trains again
    printed = capsys.readouterr().out
    assert "brax seed" not in printed and json.loads((out / "report.json").read_text()) == report
