"""The Brax trainer's entry in the trainer table (:mod:`cimppo_jax.trainers`)."""

from __future__ import annotations

import dataclasses
import os

from cimppo_jax import compat
from cimppo_jax.brax.presets import KL_TARGET, brax_config
from cimppo_jax.brax.trainer import TrainConfig

#: The config class of this trainer's runs.
CONFIG = TrainConfig


def preset(env, penalty, request):
    """The env's Brax preset; KL-PPO's ``d_targ`` is the presets' :data:`KL_TARGET` (a
    ``d_targ`` set later still wins)."""
    config = brax_config(
        env,
        penalty.replace(d_targ=KL_TARGET),
        total_steps=request.total_steps,
        backend=request.brax_backend,
        num_eval_episodes=request.num_eval_envs,
    )
    if request.env_block is not None:
        config = dataclasses.replace(config, env_block=request.env_block)
    return config


def finish(config):
    return config


def build_envs(config) -> None:
    """Builds (and caches, for the run) the training and evaluation envs of ``config``; a
    failure is one ``ValueError`` line naming the versions."""
    from cimppo_jax.brax.trainer import env_args, make_env, make_eval_env

    for make in (make_env, make_eval_env):
        try:
            make(*env_args(config))
        except Exception as e:  # whatever Brax or MuJoCo raise: named, with the versions
            v = compat.versions()
            first = str(e).strip().splitlines()[0] if str(e).strip() else ""
            raise ValueError(
                f"cannot build Brax env {config.env!r} on backend {config.backend!r} "
                f"(brax {v['brax']}, mujoco {v['mujoco']}, mujoco-mjx {v['mujoco-mjx']}): "
                f"{type(e).__name__}: {first}"
            ) from None


def preflight(config, rows, devices=None, placement="envs") -> None:
    """``rows`` rows fit the devices' mesh, and the envs build on this install."""
    from cimppo_jax.brax.mesh import check_divides, make_mesh

    check_divides(placement, rows, config.num_envs, make_mesh(devices).size)
    build_envs(config)


def run(config, seeds, *, devices=None, placement="envs", video=None, **common):
    """:func:`~cimppo_jax.brax.runner.run_brax`; with ``video``, one deterministic episode
    of the finished run's policy to ``<stem>.html`` (and a GIF beside it)."""
    from cimppo_jax.brax.runner import run_brax

    result = run_brax(config, seeds, devices=devices, placement=placement, **common)
    if video is not None and result.complete:
        record_video(config, common["out_dir"], video)
    return result


def precompile(config, seeds, *, chunk_lengths=(), grid=None, devices=None, placement="envs"):
    """Compiles the programs a :func:`run` of these arguments calls
    (:meth:`~cimppo_jax.brax.runner.BraxBackend.precompile`), without training."""
    from cimppo_jax.brax.runner import BraxBackend

    backend = BraxBackend(config, seeds, devices=devices, placement=placement, grid=grid)
    backend.precompile(chunk_lengths)


def record_video(config, out_dir, video) -> dict:
    """``<video.stem>.html``: one deterministic episode of the row ``video`` names, from the
    policy the run wrote (:func:`cimppo_jax.load_policy`)."""
    from cimppo_jax import load_policy
    from cimppo_jax.brax.video import record_episode

    policy = load_policy(out_dir, seed=video.seed, run=video.run, **video.point)
    path = f"{video.stem}.html"
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    done = record_episode(config, policy, path, seed=video.seed, gif=True)
    print(
        f"video: {path} (seed {video.seed}, return {done['return']:.1f}, "
        f"{done['length']} steps{', and a GIF' if done['gif'] else ''})"
    )
    return done
