"""Env steps/s of a MuJoCo Playground task under each MJX implementation (needs the
playground extra): ``python -m experiments.playground_impl --impl jax warp``.

Steps ``--envs`` envs with zero actions, vmapped, ``--steps`` steps in one jitted scan; the
best of 3 timed calls after a compiling one. The trainer steps ``impl="jax"``
(:mod:`cimppo_jax.brax.playground`); this is the measurement behind that choice.
"""

from __future__ import annotations

import argparse
import time


def steps_per_second(task: str, impl: str, envs: int, steps: int) -> float:
    import jax
    import jax.numpy as jnp

    from cimppo_jax.brax import playground

    env = playground.require().load(playground.check_name(task), config_overrides={"impl": impl})
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), envs))
    action = jnp.zeros((envs, env.action_size))

    @jax.jit
    def run(state):
        def body(s, _):
            return jax.vmap(env.step)(s, action), None

        return jax.lax.scan(body, state, None, length=steps)[0]

    jax.block_until_ready(run(state).obs)
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        jax.block_until_ready(run(state).obs)
        best = min(best, time.perf_counter() - t)
    return envs * steps / best


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.playground_impl", allow_abbrev=False)
    p.add_argument("--task", default="CartpoleSwingup")
    p.add_argument("--impl", nargs="+", choices=("jax", "warp"), default=["jax", "warp"])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--steps", type=int, default=100)
    args = p.parse_args(argv)
    if args.envs < 1 or args.steps < 1:
        p.error(f"--envs and --steps must be >= 1, got {args.envs} and {args.steps}")
    try:
        from cimppo_jax.brax import playground

        playground.check_name(args.task)
    except ValueError as e:
        p.error(str(e))
    for impl in args.impl:
        sps = steps_per_second(args.task, impl, args.envs, args.steps)
        print(f"{args.task} impl={impl}: {sps:,.0f} env steps/s ({args.envs} envs x {args.steps})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
