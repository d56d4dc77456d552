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


def test_ours_is_complete_only_when_every_seed_reaches_the_last_update(tmp_path):
    (tmp_path / "metrics.csv").write_text(
        "env,penalty,kernel,seed,update,eval_return\ne,clip,k,0,10,300\ne,clip,k,1,9,\n"
    )
    assert not brax_peer.ours_complete(tmp_path, [0, 1], 10)
    assert brax_peer.ours_complete(tmp_path, [0], 10)
    assert not brax_peer.ours_complete(tmp_path / "none", [0], 10)


def _files(d):
    return {p.relative_to(d).as_posix(): p.read_text() for p in d.rglob("*") if p.is_file()}


def test_kept_parts_are_the_finished_ones_and_restore_overwrites_nothing(tmp_path):
    out, kept = tmp_path / "out", tmp_path / "kept"
    (out / "ours" / "checkpoints").mkdir(parents=True)
    (out / "brax").mkdir()
    for name in (*brax_peer.OUR_FILES, "checkpoints/x.ckpt"):
        (out / "ours" / name).write_text(name)
    (out / "brax" / "seed=0.json").write_text("{}")
    (out / "brax" / "seed=1.json.tmp").write_text("torn")
    assert brax_peer.keep(out, kept, ours_done=False) == 1  # only the finished Brax seed
    assert _files(kept) == {"brax/seed=0.json": "{}"}
    assert brax_peer.keep(out, kept, ours_done=True) == 3  # no checkpoint, nothing again
    assert set(_files(kept)) == {"brax/seed=0.json", *(f"ours/{n}" for n in brax_peer.OUR_FILES)}
    fresh = tmp_path / "fresh"
    (fresh / "brax").mkdir(parents=True)
    (fresh / "brax" / "seed=0.json").write_text('{"other": 1}')
    assert brax_peer.restore(kept, fresh) == 3  # the differing seed file stays as it was
    assert (fresh / "brax" / "seed=0.json").read_text() == '{"other": 1}'
    assert (fresh / "ours" / "metrics.csv").read_text() == "metrics.csv"


@pytest.mark.slow
def test_a_tiny_comparison_writes_its_report_and_continues(tmp_path, capsys):
    out, kept = tmp_path / "peer", tmp_path / "kept"
    argv = ["--env", "CartpoleSwingup", "--total-steps", "15360", "--seeds", "2", "--out", str(out)]
    assert brax_peer.main([*argv, "--keep-rows", str(kept)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["seeds"] == [0, 1] and len(report["ours"]) == len(report["brax"]) == 2
    first = json.loads((out / "brax" / "seed=0.json").read_text())
    assert [s for s, _ in first["evals"]][-1] == 15360  # two updates of 256 x 30
    capsys.readouterr()
    assert brax_peer.main(argv) == 0  # everything finished: nothing trains again
    printed = capsys.readouterr().out
    assert "brax seed" not in printed and json.loads((out / "report.json").read_text()) == report
    assert set(_files(kept)) == {
        "report.json",
        "brax/seed=0.json",
        "brax/seed=1.json",
        *(f"ours/{n}" for n in brax_peer.OUR_FILES),
    }
    # A fresh clone: the same command restores the kept parts and trains nothing.
    fresh = tmp_path / "fresh"
    argv_fresh = [*argv[:-1], str(fresh), "--keep-rows", str(kept)]
    assert brax_peer.main(argv_fresh) == 0
    printed = capsys.readouterr().out
    assert "ours: finished earlier" in printed and "sweep:" not in printed
    assert "brax seed" not in printed
    assert json.loads((fresh / "report.json").read_text()) == report
    # Another budget against the kept parts: one line, before anything is written.
    other = tmp_path / "other"
    with pytest.raises(SystemExit):
        brax_peer.main(
            [
                "--env",
                "CartpoleSwingup",
                "--total-steps",
                "30720",
                "--seeds",
                "2",
                "--out",
                str(other),
                "--keep-rows",
                str(kept),
            ]
        )
    assert "holds another comparison" in capsys.readouterr().err and not other.exists()
