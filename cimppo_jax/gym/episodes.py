"""Single episodes on a Gymnasium env: played with any ``act(obs) -> action``, recorded as
a GIF (or ``.mp4``). The trainer's video and ``experiments.evaluate``'s share them."""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import numpy as np

from cimppo_jax.gym.envs import make_env


def play_episode(env, act: Callable, seed: int, frames=None, every: int = 1):
    """``(return, length)`` of one episode of ``env`` from ``reset(seed=seed)``.

    ``act`` maps one float32 observation to one action. With a list ``frames``, the env's
    ``render()`` is appended at the reset, every ``every``-th step and the last one.
    """
    obs, _ = env.reset(seed=int(seed))
    if frames is not None:
        frames.append(env.render())
    ret, length, done = 0.0, 0, False
    while not done:
        action = np.asarray(act(np.asarray(obs, np.float32)))
        obs, reward, terminated, truncated, _ = env.step(action)
        ret, length, done = ret + float(reward), length + 1, terminated or truncated
        if frames is not None and (length % every == 0 or done):
            frames.append(env.render())
    return ret, length


def record_episode(
    env_id: str,
    act: Callable,
    seed: int,
    path,
    max_episode_steps: int | None = None,
    fps: int = 30,
    every: int | None = None,
    max_frames: int = 300,
):
    """One episode of ``act`` on ``env_id`` rendered off-screen and saved to ``path``.

    ``every`` keeps one frame in ``every`` (default: enough to keep a full-length episode
    within ``max_frames``); the file plays at ``fps / every``. Returns ``(return, length)``.
    """
    for var in ("SDL_VIDEODRIVER", "SDL_AUDIODRIVER"):  # pygame renders off-screen
        os.environ.setdefault(var, "dummy")
    env = make_env(env_id, max_episode_steps, render_mode="rgb_array")
    if every is None:
        limit = max_episode_steps or getattr(env.spec, "max_episode_steps", None) or 1000
        every = max(1, math.ceil(limit / max_frames))
    frames = []
    try:
        ret, length = play_episode(env, act, seed, frames, every)
    finally:
        env.close()
    save_frames(frames, path, fps=max(1, round(fps / every)))
    return ret, length


def save_frames(frames, path, fps: int = 30):
    """Writes RGB frames ``[H, W, 3]`` to ``path``: GIF via Pillow, else via imageio."""
    path = str(path)
    if path.lower().endswith(".gif"):
        from PIL import Image

        images = [Image.fromarray(np.asarray(f, np.uint8)) for f in frames]
        images[0].save(
            path, save_all=True, append_images=images[1:], duration=math.ceil(1000 / fps), loop=0
        )
        return path
    try:
        import imageio.v2 as imageio
    except ImportError as e:  # pragma: no cover - depends on the optional extra
        raise ImportError(
            f"writing {path!r} needs imageio (pip install 'cimppo-jax[video]'); "
            "or use a .gif path, which only needs Pillow"
        ) from e
    imageio.mimwrite(path, [np.asarray(f, np.uint8) for f in frames], fps=fps)
    return path
