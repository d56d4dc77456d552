"""Evaluates the trained policies of a sweep (Brax and Gymnasium runs); optionally GIFs.

Examples::

    python -m experiments.evaluate --out runs/sweep-20250101-120000
    python -m experiments.evaluate --out runs/x --env Pendulum-v1 --penalty clip \\
        --episodes 20 --video

Reads each run's config from the resolved configs in ``<out>/config.json`` (what the
sweep ran, not the flags it was given) and its policies from ``<out>/policies/`` (written
when a run finishes, :func:`cimppo_jax.load_policy`; no trainer or checkpoint is
rebuilt), and plays ``--episodes`` episodes per seed with the deterministic (mean)
action, on evaluation envs seeded apart from the training ones and from the sweep's own
evaluations. Prints a table
and merges the results into ``<out>/evaluation.json`` (an entry per run; runs not
evaluated this time keep theirs). A run that trained a hyper-parameter grid (its record's
``grid``, see ``experiments.sweep``) has a policy per grid point and seed; its entry then
also holds ``points``, one result per grid point (a table line each). ``--video``
(Gymnasium runs) writes ``<out>/videos/<run>_seed<k>.gif`` (``--video-format mp4`` needs imageio).

Everything is checked before anything is evaluated or written: an unknown ``--env`` or
``--penalty``, a run without policies or a config that no longer builds is a one-line
error naming the valid choices (exit 2).
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from cimppo_jax import analysis
from cimppo_jax.compat import training_jit
from cimppo_jax.ppo.grid import grid_points
from cimppo_jax.sweep.run import Run
from cimppo_jax.trainers import TRAINERS, get_trainer

#: Offset of the evaluation rounds here from the sweep's (which use the update number).
EVAL_ROUND = 10**6


def row_policies(out_dir, name, seeds, grid=None) -> list:
    """The :class:`~cimppo_jax.policy.Policy` of each row of run ``name``, in its row order
    (the points of ``grid`` x ``seeds``, point-major), from ``<out>/policies/``; ``[]`` if it
    wrote none."""
    from cimppo_jax.policy import load_policy, policy_paths

    points = grid_points(dict(grid)) if grid else [{}]
    if not any(f"{os.sep}{name}{os.sep}" in p for p in policy_paths(out_dir)):
        return []
    return [load_policy(out_dir, seed=s, run=name, **point) for point in points for s in seeds]


def has_policies(out_dir, cell) -> bool:
    return bool(row_policies(out_dir, cell["name"], cell["seeds"], cell.get("grid")))


def evaluate_brax(config, policies, episodes, update) -> np.ndarray:
    """Mean deterministic return of ``episodes`` episodes per row, with the trainer's
    evaluation function and evaluation keys (apart from the sweep's own rounds)."""
    import jax

    from cimppo_jax.brax.runner import EVAL_KEY_SALT
    from cimppo_jax.brax.trainer import make_evaluate

    evaluate = training_jit(make_evaluate(config.replace(num_eval_episodes=episodes)))
    out = []
    for policy in policies:
        key = jax.random.fold_in(
            jax.random.PRNGKey(int(policy.info["seed"])), EVAL_KEY_SALT + EVAL_ROUND + update
        )
        out.append(float(evaluate(policy.params, key)["eval_return"]))
    return np.asarray(out)


def evaluate_gym(config, policies, episodes):
    """``(returns, lengths)`` ``[rows, episodes]``: one env episode per evaluation seed, the
    seeds the trainer's evaluation draws (stream ``EVAL_STREAM``, round ``EVAL_ROUND``)."""
    from cimppo_jax.gym.envs import make_env
    from cimppo_jax.gym.episodes import play_episode
    from cimppo_jax.gym.trainer import EVAL_STREAM
    from cimppo_jax.ppo.rows import sub_env_seeds

    returns, lengths = [], []
    env = make_env(config.env, config.max_episode_steps)
    try:
        for policy in policies:
            seeds = sub_env_seeds([policy.info["seed"]], episodes, EVAL_ROUND, EVAL_STREAM)
            r_row, l_row = [], []
            for seed in seeds:
                ret, length = play_episode(env, policy.act, seed)
                r_row.append(ret)
                l_row.append(length)
            returns.append(r_row)
            lengths.append(l_row)
    finally:
        env.close()
    return np.asarray(returns), np.asarray(lengths)


def record_video(config, policy, path, max_frames: int = 300, fps: int = 30):
    """One deterministic episode of ``policy`` saved as a GIF (or ``.mp4``), from the
    trainer's video seed (stream ``VIDEO_STREAM``). Returns ``(return, length)``."""
    from cimppo_jax.gym.episodes import record_episode
    from cimppo_jax.gym.trainer import VIDEO_STREAM
    from cimppo_jax.ppo.rows import sub_env_seeds

    seed = sub_env_seeds([policy.info["seed"]], 1, 0, VIDEO_STREAM)[0]
    return record_episode(
        config.env, policy.act, seed, path, config.max_episode_steps, fps=fps, max_frames=max_frames
    )


def evaluate_cell(out_dir, run: Run, episodes, video=None, seed_index=0) -> dict:
    """The evaluation record of one recorded run, from its policy files (no trainer is
    rebuilt): per-row mean returns (and, Gymnasium, each episode).

    A grid run (``run.grid``) has a row per point x seed: ``mean_return_per_seed`` then
    lists every row (point-major), and ``points`` holds each point's own
    ``mean_return_per_seed`` and ``mean_return``.
    """
    config, seeds, grid = run.config, list(run.seeds), run.grid or None
    policies = row_policies(out_dir, run.name, seeds, grid)
    update = int(policies[0].info["update"])
    result = {"name": run.name, "kind": run.kind, **run.ids}
    if not get_trainer(run.kind).host_episodes:  # a Brax policy plays in Brax
        per_seed = evaluate_brax(config, policies, episodes, update)
    else:
        returns, lengths = evaluate_gym(config, policies, episodes)
        per_seed = returns.mean(axis=1)
        result.update(returns=returns.tolist(), lengths=lengths.tolist())
        if video:
            os.makedirs(os.path.join(out_dir, "videos"), exist_ok=True)
            path = os.path.join(out_dir, "videos", f"{run.name}_seed{seeds[seed_index]}.{video}")
            ret, length = record_video(config, policies[seed_index], path)
            result["video"] = {"path": path, "return": ret, "length": length}
    per_seed = np.asarray(per_seed)
    result.update(
        update=update,
        step=update * config.steps_per_update,
        seeds=seeds,
        episodes=episodes,
        mean_return_per_seed=per_seed.tolist(),
        mean_return=float(np.mean(per_seed)),
    )
    if grid:
        by_point = per_seed.reshape(-1, len(seeds))  # rows are point-major
        result["points"] = [
            {
                "grid_point": point,
                "mean_return_per_seed": returns.tolist(),
                "mean_return": float(np.mean(returns)),
            }
            for point, returns in zip(run.points, by_point, strict=True)
        ]
    return result


def select(record, out_dir, envs, penalties, kinds) -> list[Run]:
    """The recorded runs to evaluate, rebuilt from their records; ValueError names the
    choices."""
    if "cells" not in record:
        raise ValueError(
            f"{out_dir}/config.json holds no resolved configs (written by an older sweep); "
            f"run its command again with --resume to record them: {record.get('command')}"
        )
    cells = [c for c in record["cells"] if c["kind"] in kinds]
    if not cells:
        raise ValueError(f"{out_dir} holds no {' or '.join(kinds)} runs")
    if envs:
        known = list(dict.fromkeys(c["env"] for c in cells))
        wanted = []
        for name in envs:
            if name not in known and any(get_trainer(k).host_episodes for k in kinds):
                from cimppo_jax.gym.envs import is_gym_env, resolve_env

                name = resolve_env(name, notify=None) if is_gym_env(name) else name
            if name not in known:
                raise ValueError(f"unknown env {name!r} in {out_dir}; valid choices are {known}")
            wanted.append(name)
        cells = [c for c in cells if c["env"] in wanted]
    if penalties:
        known = list(dict.fromkeys(c["penalty"] for c in cells))
        unknown = [p for p in penalties if p not in known]
        if unknown:
            raise ValueError(
                f"unknown penalty {unknown[0]!r} among these runs; valid choices are {known}"
            )
        cells = [c for c in cells if c["penalty"] in penalties]
    missing = [c["name"] for c in cells if not has_policies(out_dir, c)]
    if missing:
        ready = [
            c["name"] for c in record["cells"] if c["kind"] in kinds and has_policies(out_dir, c)
        ]
        raise ValueError(
            f"no policy of {missing} in {out_dir}/policies (a run writes them when it "
            f"finishes: --resume it); runs that can be evaluated: {ready}"
        )
    runs = []
    for c in cells:
        try:
            runs.append(Run.from_record(c))
        except (ValueError, TypeError) as e:
            raise ValueError(f"cannot rebuild the config of {c['name']}: {e}") from e
    return runs


def main(argv=None, kinds=tuple(TRAINERS), prog="python -m experiments.evaluate"):
    p = argparse.ArgumentParser(
        allow_abbrev=False,
        prog=prog,
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, help="the sweep's output directory")
    p.add_argument("--env", nargs="+", default=None, help="only these tasks")
    p.add_argument("--penalty", nargs="+", default=None, help="only these penalties")
    p.add_argument("--episodes", type=int, default=10, help="episodes per seed")
    p.add_argument(
        "--video", action="store_true", help="save one episode of the first seed (Gymnasium runs)"
    )
    p.add_argument("--video-format", default="gif", choices=["gif", "mp4"])
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error(f"--episodes must be >= 1, got {a.episodes}")
    path = os.path.join(a.out, "evaluation.json")
    try:
        record = analysis.load_record(a.out)
        runs = select(record, a.out, a.env, a.penalty, kinds)
        earlier = analysis.load_json(path) if os.path.exists(path) else []
    except ValueError as e:
        p.error(str(e))
    brax = [r.name for r in runs if not get_trainer(r.kind).host_episodes]
    if a.video and brax:
        p.error(f"--video renders Gymnasium runs only; leave out the Brax runs {brax} with --env")
    results = []
    for run in runs:
        r = evaluate_cell(a.out, run, a.episodes, a.video_format if a.video else None)
        results.append(r)
        lines = [("", r["mean_return_per_seed"])]
        if "points" in r:  # a line per grid point
            lines = [
                (
                    " " + ",".join(f"{k}={v:g}" for k, v in p["grid_point"].items()),
                    p["mean_return_per_seed"],
                )
                for p in r["points"]
            ]
        for i, (point, returns) in enumerate(lines):
            mean, half = analysis.mean_ci95(returns)
            ci = "" if np.isnan(half) else f" ± {half:.1f}"
            video = f"  video {r['video']['path']}" if "video" in r and i == 0 else ""
            print(
                f"{r['env']:<28} {r['penalty']:<6} {r['kernel']:<12}{point} step "
                f"{r['step']:>9}  mean return {mean:.1f}{ci} over {len(r['seeds'])} seeds x "
                f"{a.episodes} episodes{video}"
            )
    done = {r["name"] for r in results}
    kept = [
        r
        for r in earlier
        if r.get("name", "_".join(str(r.get(k)) for k in ("env", "penalty", "kernel"))) not in done
    ]
    analysis.write_json(path, kept + results)
    print(f"evaluation in {path}" + (f" ({len(kept)} earlier entries kept)" if kept else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
