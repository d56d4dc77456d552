"""Evaluates the trained policies of a sweep's Gymnasium runs; optionally saves a GIF.

Examples::

    python -m experiments.evaluate_gym --out runs/sweep-20250101-120000
    python -m experiments.evaluate_gym --out runs/x --env Pendulum-v1 --penalty clip \\
        --episodes 20 --video

Rebuilds each run's configuration from ``<out>/config.json``, restores its latest
checkpoint and plays ``--episodes`` episodes per seed with the deterministic (mean) action,
on evaluation envs seeded apart from the training ones. Prints a table and writes
``<out>/evaluation.json``; ``--video`` writes ``<out>/videos/<run>_seed<k>.gif``
(``render_mode="rgb_array"``; ``--video-format mp4`` needs imageio).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from cimppo_jax.gym.trainer import GymTrainer
from cimppo_jax.runs.checkpoint import Checkpointer


def sweep_args(out_dir):
    """The sweep's arguments, as saved in ``config.json`` (defaults for anything missing)."""
    from experiments.sweep import build_parser

    with open(os.path.join(out_dir, "config.json")) as f:
        saved = json.load(f)["args"]
    args = build_parser().parse_args([])
    vars(args).update(saved)
    return args


def evaluate_run(args, env, penalty, kernel, out_dir, episodes, video=None, seed_index=0):
    """``{"seeds", "returns" [S, N], "lengths", "update", ...}`` of one run's checkpoint."""
    from experiments.sweep_gym import gym_config

    config = gym_config(args, env, penalty, kernel)
    seeds = list(range(args.seed_offset, args.seed_offset + args.seeds))
    name = f"{env}_{penalty}_{kernel}"
    ckpt = Checkpointer(os.path.join(out_dir, "checkpoints", name))
    trainer = GymTrainer(config, seeds)
    try:
        restored = ckpt.restore(trainer.init_state())
        if restored is None:
            return None
        update, state, _ = restored
        returns, lengths = trainer.evaluate(state.learner.params, episodes, round_=10**6)
        result = {"env": env, "penalty": penalty, "kernel": kernel, "update": int(update),
                  "step": int(update) * config.steps_per_update, "seeds": seeds,
                  "returns": returns.tolist(), "lengths": lengths.tolist(),
                  "mean_return": float(returns.mean())}  # fmt: skip
        if video:
            os.makedirs(os.path.join(out_dir, "videos"), exist_ok=True)
            path = os.path.join(out_dir, "videos", f"{name}_seed{seeds[seed_index]}.{video}")
            _, ret, length = trainer.record_episode(state.learner.params, path, seed_index)
            result["video"] = {"path": path, "return": ret, "length": length}
        return result
    finally:
        trainer.close()
        ckpt.close()


def main(argv=None):
    from experiments import stats
    from experiments.sweep import make_cells

    p = argparse.ArgumentParser(prog="python -m experiments.evaluate_gym", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--out", required=True, help="the sweep's output directory")
    p.add_argument("--env", nargs="+", default=None, help="only these tasks")
    p.add_argument("--penalty", nargs="+", default=None, help="only these penalties")
    p.add_argument("--episodes", type=int, default=10, help="episodes per seed")
    p.add_argument("--video", action="store_true", help="save one episode of the first seed")
    p.add_argument("--video-format", default="gif", choices=["gif", "mp4"])
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error(f"--episodes must be >= 1, got {a.episodes}")
    try:
        args = sweep_args(a.out)
        cells = [c for c in make_cells(args) if c[0] == "gym"]
    except (OSError, ValueError, KeyError) as e:
        p.error(f"cannot read the sweep in {a.out!r}: {e}")
    if a.env:
        from cimppo_jax.gym.envs import expand_envs

        wanted = expand_envs(a.env)
        cells = [c for c in cells if c[1] in wanted]
    if a.penalty:
        cells = [c for c in cells if c[2] in a.penalty]
    results = []
    for _, env, pen, kern in cells:
        r = evaluate_run(args, env, pen, kern, a.out, a.episodes,
                         a.video_format if a.video else None)  # fmt: skip
        if r is None:
            print(f"{env} {pen} {kern}: no checkpoint, skipped")
            continue
        results.append(r)
        mean, half = stats.mean_ci95(np.asarray(r["returns"]).mean(axis=1))
        ci = "" if np.isnan(half) else f" ± {half:.1f}"
        print(f"{env:<28} {pen:<6} {kern:<12} step {r['step']:>9}  "
              f"mean return {mean:.1f}{ci} over {len(r['seeds'])} seeds x {a.episodes} episodes"
              + (f"  video {r['video']['path']}" if "video" in r else ""))  # fmt: skip
    path = os.path.join(a.out, "evaluation.json")
    with open(path, "w") as f:
        json.dump(results, f, indent=2)
    print(f"evaluation in {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
