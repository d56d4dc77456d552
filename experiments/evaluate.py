"""Evaluates the trained policies of a sweep (Brax and Gymnasium runs); optionally GIFs.

Examples::

    python -m experiments.evaluate --out runs/sweep-20250101-120000
    python -m experiments.evaluate --out runs/x --env Pendulum-v1 --penalty clip \\
        --episodes 20 --video

Rebuilds each run's config from the resolved configs in ``<out>/config.json`` (what the
sweep ran, not the flags it was given), restores the run's latest checkpoint and plays
``--episodes`` episodes per seed with the deterministic (mean) action, on evaluation envs
seeded apart from the training ones and from the sweep's own evaluations. Prints a table
and merges the results into ``<out>/evaluation.json`` (an entry per run; runs not
evaluated this time keep theirs). A run that trained a hyper-parameter grid (its record's
``grid``, see ``experiments.sweep``) is rebuilt with that grid, so that its checkpoint of
points x seeds rows restores; its entry then also holds ``points``, one result per grid
point (a table line each). ``--video`` (Gymnasium runs) writes
``<out>/videos/<run>_seed<k>.gif`` (``--video-format mp4`` needs imageio).

Everything is checked before anything is evaluated or written: an unknown ``--env`` or
``--penalty``, a run without a checkpoint or a config that no longer builds is a one-line
error naming the valid choices (exit 2).
"""

from __future__ import annotations

import argparse
import functools
import os
import sys

import numpy as np

from cimppo_jax import analysis
from cimppo_jax.compat import training_jit
from cimppo_jax.runs.configio import config_from_dict

#: Offset of the evaluation rounds here from the sweep's (which use the update number).
EVAL_ROUND = 10**6


def config_classes() -> dict:
    """``{kind: config class}`` of the recorded runs."""
    from cimppo_jax.brax.trainer import TrainConfig
    from cimppo_jax.gym.trainer import GymTrainConfig

    return {"brax": TrainConfig, "gym": GymTrainConfig}


def checkpoint_dir(out_dir, cell) -> str:
    return os.path.join(out_dir, "checkpoints", cell["name"])


def has_checkpoint(out_dir, cell) -> bool:
    path = checkpoint_dir(out_dir, cell)
    # Orbax names each saved step's directory by its number (a partial save has a suffix).
    return os.path.isdir(path) and any(n.isdigit() for n in os.listdir(path))


def evaluate_brax(config, seeds, ckpt, episodes, grid=None):
    """``(update, returns [R])``: mean deterministic return of ``episodes`` episodes per row.

    A row per seed, or with ``grid`` (``{name: values}``) per grid point x seed, point-major,
    as :class:`cimppo_jax.brax.runner.BraxBackend` trained them.
    """
    import jax

    from cimppo_jax.brax.runner import EVAL_KEY_SALT, seed_keys
    from cimppo_jax.brax.trainer import init_train_state, make_evaluate
    from cimppo_jax.ppo.grid import grid_points, stack_hparams

    points = grid_points(grid) if grid else [{}]
    rows = [s for _ in points for s in seeds]
    keys = seed_keys(rows)
    if grid:  # the state's shapes are those of the stacked rows; their values are restored

        def init(key, hparams):
            return init_train_state(config.replace(hparams=hparams), key)

        hparams = stack_hparams(config.hparams, [p for p in points for _ in seeds])
        like = jax.jit(jax.vmap(init))(keys, hparams)
    else:
        like = jax.jit(jax.vmap(functools.partial(init_train_state, config)))(keys)
    update, state, _ = ckpt.restore(like)
    evaluate = training_jit(jax.vmap(make_evaluate(config.replace(num_eval_episodes=episodes))))
    eval_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(
        keys, EVAL_KEY_SALT + EVAL_ROUND + int(update)
    )
    return int(update), np.asarray(evaluate(state.learner.params, eval_keys)["eval_return"])


def evaluate_cell(out_dir, cell, config, episodes, video=None, seed_index=0) -> dict:
    """The evaluation record of one run: per-seed mean returns (and, Gymnasium, each episode).

    A grid run (``cell["grid"]``) has a row per point x seed: ``mean_return_per_seed``
    then lists every row (point-major), and ``points`` holds each point's own
    ``mean_return_per_seed`` and ``mean_return``.
    """
    from cimppo_jax.runs.checkpoint import Checkpointer

    seeds = [int(s) for s in cell["seeds"]]
    grid = cell.get("grid") or None
    ckpt = Checkpointer(checkpoint_dir(out_dir, cell))
    result = {k: cell[k] for k in ("name", "kind", "env", "penalty", "kernel")}
    try:
        if cell["kind"] == "brax":
            update, per_seed = evaluate_brax(config, seeds, ckpt, episodes, grid=grid)
        else:
            from cimppo_jax.gym.trainer import GymTrainer

            trainer = GymTrainer(config, seeds, grid=grid)
            try:
                update, state, _ = ckpt.restore(trainer.init_state())
                returns, lengths = trainer.evaluate(
                    state.learner.params, episodes, round_=EVAL_ROUND
                )
                per_seed = returns.mean(axis=1)
                result.update(returns=returns.tolist(), lengths=lengths.tolist())
                if video:
                    os.makedirs(os.path.join(out_dir, "videos"), exist_ok=True)
                    path = os.path.join(
                        out_dir, "videos", f"{cell['name']}_seed{seeds[seed_index]}.{video}"
                    )
                    _, ret, length = trainer.record_episode(state.learner.params, path, seed_index)
                    result["video"] = {"path": path, "return": ret, "length": length}
            finally:
                trainer.close()
    finally:
        ckpt.close()
    per_seed = np.asarray(per_seed)
    result.update(
        update=int(update),
        step=int(update) * config.steps_per_update,
        seeds=seeds,
        episodes=episodes,
        mean_return_per_seed=per_seed.tolist(),
        mean_return=float(np.mean(per_seed)),
    )
    if grid:
        from cimppo_jax.ppo.grid import grid_points

        by_point = per_seed.reshape(-1, len(seeds))  # rows are point-major
        result["points"] = [
            {
                "grid_point": point,
                "mean_return_per_seed": returns.tolist(),
                "mean_return": float(np.mean(returns)),
            }
            for point, returns in zip(grid_points(grid), by_point, strict=True)
        ]
    return result


def select(record, out_dir, envs, penalties, kinds):
    """The recorded runs to evaluate and their rebuilt configs; ValueError names the choices."""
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
            if name not in known and "gym" in kinds:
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
    missing = [c["name"] for c in cells if not has_checkpoint(out_dir, c)]
    if missing:
        ready = [
            c["name"] for c in record["cells"] if c["kind"] in kinds and has_checkpoint(out_dir, c)
        ]
        raise ValueError(
            f"no checkpoint of {missing} in {out_dir}/checkpoints; runs that "
            f"can be evaluated: {ready}"
        )
    classes = config_classes()
    configs = []
    for c in cells:
        try:
            configs.append(config_from_dict(classes[c["kind"]], c["config"]))
        except (ValueError, TypeError) as e:
            raise ValueError(f"cannot rebuild the config of {c['name']}: {e}") from e
    return cells, configs


def main(argv=None, kinds=("brax", "gym"), prog="python -m experiments.evaluate"):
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
        cells, configs = select(record, a.out, a.env, a.penalty, kinds)
        earlier = analysis.load_json(path) if os.path.exists(path) else []
    except ValueError as e:
        p.error(str(e))
    if a.video and any(c["kind"] != "gym" for c in cells):
        brax = [c["name"] for c in cells if c["kind"] != "gym"]
        p.error(f"--video renders Gymnasium runs only; leave out the Brax runs {brax} with --env")
    results = []
    for cell, config in zip(cells, configs, strict=True):
        r = evaluate_cell(a.out, cell, config, a.episodes, a.video_format if a.video else None)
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
