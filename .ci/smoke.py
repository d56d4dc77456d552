"""CI: one short training run on each side of the project, reported as one line.

Run in the install of the newest versions (``.ci/run``): a Brax env on each pipeline the
presets use and a Gymnasium env, one update each through the runners (checkpoints and
logs included). It always exits 0: a new upstream release is seen, not suffered.
"""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
import traceback


def _brax(backend: str, out: str) -> None:
    from cimppo_jax import PenaltyConfig
    from cimppo_jax.brax.runner import run_brax
    from cimppo_jax.brax.trainer import TrainConfig
    from cimppo_jax.ppo.config import Hyperparams, PPOConfig
    from cimppo_jax.runs.loop import RunOptions

    config = TrainConfig(
        env="inverted_pendulum",
        backend=backend,
        num_envs=8,
        unroll_length=4,
        total_steps=32,
        num_eval_episodes=2,
        max_episode_steps=20,
        ppo=PPOConfig(num_minibatches=1, num_epochs=1),
        hparams=Hyperparams(penalty=PenaltyConfig(penalty="cim")),
    )
    run_brax(config, [0], out_dir=out, options=RunOptions(progress=False))


def _gym(out: str) -> None:
    from cimppo_jax.gym.presets import make_config
    from cimppo_jax.gym.runner import run_gym
    from cimppo_jax.runs.loop import RunOptions

    config = make_config("tuned", "Pendulum-v1", "clip", "gaussian", total_steps=1)
    ppo = config.ppo.replace(num_minibatches=1, num_epochs=1)
    config = config.replace(
        num_envs=2, unroll_length=8, total_steps=16, num_eval_episodes=1, ppo=ppo
    )
    run_gym(config, [0], out_dir=out, options=RunOptions(progress=False))


def main() -> int:
    from cimppo_jax import compat

    v = compat.versions()
    shown = ", ".join(f"{k} {v[k]}" for k in ("jax", "flax", "brax", "mujoco", "gymnasium"))
    results = []
    for name, job in (
        ("brax/generalized", lambda d: _brax("generalized", d)),
        ("brax/mjx", lambda d: _brax("mjx", d)),
        ("gym/Pendulum-v1", _gym),
    ):
        with tempfile.TemporaryDirectory() as d:
            log = io.StringIO()
            try:
                with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                    job(d)
                results.append(f"{name} ok")
            except Exception as e:  # reported, never raised: see the module docstring
                first = str(e).strip().splitlines()[0] if str(e).strip() else ""
                results.append(f"{name} FAILED ({type(e).__name__}: {first[:300]})")
                traceback.print_exc(file=sys.stderr)
    failed = sum("FAILED" in r for r in results)
    verdict = f"{failed} of {len(results)} failed" if failed else "all passed"
    print(f"drift smoke ({shown}): " + "; ".join(results) + f" -> {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
