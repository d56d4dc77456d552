"""One deterministic Brax episode of a trained policy, as an HTML replay (and a GIF).

:func:`record_episode` steps the run's evaluation env (:func:`make_eval_env`, one env)
with a policy's deterministic action (a :class:`cimppo_jax.policy.Policy` from
``load_policy``: the trainer's deterministic evaluation) until the episode ends or reaches
its length, in one compiled ``lax.scan``, and writes ``brax.io.html.render`` of the
episode's pipeline states: a self-contained page with Brax's viewer (loaded from its CDN)
and the trajectory. A GIF (``brax.io.image``, MuJoCo's renderer) needs an OpenGL backend;
it is written only when asked for and ``MUJOCO_GL`` names one (``egl``, ``osmesa``), as an
unusable backend can abort the process rather than raise. A MuJoCo Playground env's
``mjx.Data`` is replayed the same way, through :func:`replay_state`.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np

from cimppo_jax.brax.trainer import TrainConfig, env_args, make_eval_env

#: Folded into the seed's key for the video's reset (apart from training and evaluation).
VIDEO_KEY_SALT = 0x5EED_F11


def replay_state(p):
    """``p`` as a state Brax's viewer (``x``) and renderer (``q``, ``qd``) read: a Brax
    pipeline state as it is; a Playground env's ``mjx.Data`` as ``brax.base.State`` (its
    bodies' ``xpos``/``xquat`` without the world body, ``qpos``, ``qvel``)."""
    if hasattr(p, "x"):
        return p
    from brax import base

    x = base.Transform(pos=p.xpos[..., 1:, :], rot=p.xquat[..., 1:, :])
    return base.State(q=p.qpos, qd=p.qvel, x=x, xd=None, contact=None)


def _rollout(config: TrainConfig, policy, seed: int):
    """``(template state, x, q, qd, rewards, alive)`` of one episode, stacked over steps
    (the reset state first)."""
    env = make_eval_env(*env_args(config))
    steps = math.ceil(config.episode_length / config.action_repeat)

    @jax.jit
    def run(key):
        state = env.reset(key[None])  # a batch of one env

        def step(carry, _):
            state, alive = carry
            nxt = env.step(state, policy.act_batch(state.obs))
            p = replay_state(nxt.pipeline_state)
            out = (p.x, p.q, p.qd, nxt.reward[0], alive)
            return (nxt, alive * (1.0 - nxt.done[0])), out

        _, out = jax.lax.scan(step, (state, jnp.float32(1.0)), None, length=steps)
        return replay_state(state.pipeline_state), out

    key = jax.random.fold_in(jax.random.PRNGKey(int(seed)), VIDEO_KEY_SALT)
    first, (x, q, qd, reward, alive) = jax.device_get(run(key))
    return env.sys, first, x, q, qd, np.asarray(reward), np.asarray(alive)


def record_episode(config: TrainConfig, policy, path, seed: int = 0, gif: bool = False) -> dict:
    """Writes one deterministic episode of ``policy`` on ``config``'s env to ``path``
    (HTML) and, with ``gif`` and a ``MUJOCO_GL`` backend, ``path`` with ``.gif``.

    ``seed`` seeds the env's reset. Returns ``{"path", "gif", "return", "length",
    "frames"}``: ``length`` counts env steps (the policy's decisions; each is
    ``action_repeat`` physics steps), ``frames`` the states in the replay (the reset state
    and one per step up to the episode's end).
    """
    from brax.io import html

    sys, first, x, q, qd, reward, alive = _rollout(config, policy, seed)
    length = int(alive.sum())  # steps taken while the episode ran (the last one ends it)
    one = jax.tree.map(lambda a: a[0], first)  # the reset state, unbatched
    # The viewer reads each state's x (positions and rotations); the GIF its q and qd.
    states = [one] + [
        one.replace(x=jax.tree.map(lambda a, i=i: a[i, 0], x), q=q[i, 0], qd=qd[i, 0])  # fmt: skip
        for i in range(length)
    ]
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        f.write(html.render(sys, states))
    gif_path = None
    if gif and os.environ.get("MUJOCO_GL"):
        gif_path = _write_gif(sys, states, os.path.splitext(path)[0] + ".gif")
    return {
        "path": path,
        "gif": gif_path,
        "return": float((reward * alive).sum()),
        "length": length,
        "frames": len(states),
    }


def _write_gif(sys, states, path, max_frames: int = 300, fps: int = 30):
    """A GIF of ``states`` (at most ``max_frames``); ``None``, with a notice, if MuJoCo's
    renderer fails."""
    from brax.io import image
    from PIL import Image

    every = max(1, math.ceil(len(states) / max_frames))
    try:
        frames = image.render_array(sys, states[::every], height=240, width=320)
    except Exception as e:  # no usable OpenGL context: the HTML replay stands alone
        print(f"no GIF ({os.environ.get('MUJOCO_GL')}): {type(e).__name__}: {e}")
        return None
    images = [Image.fromarray(np.asarray(f)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path
