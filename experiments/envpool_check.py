"""The envpool backend against Gymnasium and against envpool itself: fidelity, speed, learning.

    python -m experiments.envpool_check --out runs/envpool_check --sections fidelity speed
    python -m experiments.envpool_check --out runs/envpool_check --sections learn \\
        --envs Pendulum-v1 --seeds 2 --total-steps 300000

Sections (each prints its figures and writes ``<out>/<section>.json``):

* ``fidelity``: per task, the observation and action spaces and the time limit of envpool's
  pool and of Gymnasium's env (``cimppo_jax.gym.envs.make_env``), and the reward scale:
  mean and std of the return and of the per-step reward of ``--episodes`` uniformly random
  episodes on each.
* ``speed``: per task, at the ``tuned`` preset's env count and unroll (or ``--num-envs`` /
  ``--unroll``): envpool's raw stepping rate (uniform random actions, stepped by its XLA
  ``step`` in a jitted ``lax.scan`` of one unroll), the fused rollout's (the policy acting
  and envpool stepping in the same scan, no update), the envpool backend's training steps/s
  (chunks of ``--updates`` updates after one compiled warm-up chunk), and with ``--gym``
  the host adapter's (``GymBackend``) at the same preset.
* ``learn``: the ``tuned`` preset on the envpool backend (``run_envpool``), ``--seeds``
  seeds, ``--total-steps``: the final deterministic evaluation return of each seed; then
  the trained policies evaluated on envpool and on Gymnasium, ``--transfer`` episodes per
  seed each, with 95% t intervals.

Wall-clock figures depend on what else the machine runs: the JSON records the load
average before and after each section.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from cimppo_jax.compat import avoid_cpu_scheduler_stall

SECTIONS = ("fidelity", "speed", "learn")
CHECKED_TASKS = (
    "Pendulum-v1",
    "LunarLanderContinuous-v3",
    "BipedalWalker-v3",
    "BipedalWalkerHardcore-v3",
)


def _space(space):
    import numpy as np

    low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    return {"shape": list(space.shape), "low": low.tolist(), "high": high.tolist()}


def _random_episodes(reset, step, low, high, episodes, seed):
    # Returns and per-step rewards of `episodes` uniform-random episodes, one env.
    import numpy as np

    rng = np.random.default_rng(seed)
    returns, rewards, lengths = [], [], []
    for _ in range(episodes):
        reset()
        ret, n, done = 0.0, 0, False
        while not done:
            r, done = step(rng.uniform(low, high).astype(np.float32))
            ret, n = ret + r, n + 1
            rewards.append(r)
        returns.append(ret)
        lengths.append(n)
    return {
        "return_mean": float(np.mean(returns)),
        "return_std": float(np.std(returns)),
        "reward_mean": float(np.mean(rewards)),
        "reward_std": float(np.std(rewards)),
        "length_mean": float(np.mean(lengths)),
    }


def _pool_reset(pool):
    # A pool resets an env on the step after its episode's end (reward 0, action ignored):
    # that step, not a reset call, starts every episode but the first.
    import numpy as np

    started = []

    def reset():
        if started:
            pool.step(np.zeros((1,) + pool.action_space.shape, np.float32))
        else:
            pool.reset()
            started.append(True)

    return reset


def fidelity(args):
    import numpy as np

    from cimppo_jax.envpool.envs import make_pool
    from cimppo_jax.gym.envs import make_env

    out = {}
    for name in args.envs:
        env = make_env(name)
        pool = make_pool(name, 1, [args.seed])
        low, high = env.action_space.low, env.action_space.high

        def gym_reset(env=env):
            env.reset(seed=int(np.random.default_rng().integers(2**31)))

        def gym_step(a, env=env):
            _, r, term, trunc, _ = env.step(a)
            return float(r), bool(term or trunc)

        def pool_step(a, pool=pool):
            _, r, term, trunc, _ = pool.step(a[None])
            return float(r[0]), bool(term[0] or trunc[0])

        row = {
            "gymnasium": {
                "obs": _space(env.observation_space),
                "action": _space(env.action_space),
                "max_episode_steps": env.spec.max_episode_steps,
                **_random_episodes(gym_reset, gym_step, low, high, args.episodes, args.seed),
            },
            "envpool": {
                "obs": _space(pool.observation_space),
                "action": _space(pool.action_space),
                "max_episode_steps": int(pool.spec.config.max_episode_steps),
                **_random_episodes(
                    _pool_reset(pool), pool_step, low, high, args.episodes, args.seed + 1
                ),
            },
        }
        env.close()
        pool.close()
        g, e = row["gymnasium"], row["envpool"]
        print(
            f"{name}: obs {g['obs']['shape']} / {e['obs']['shape']}, action "
            f"[{g['action']['low']}, {g['action']['high']}] / [{e['action']['low']}, "
            f"{e['action']['high']}], limit {g['max_episode_steps']} / {e['max_episode_steps']}, "
            f"random return {g['return_mean']:.1f}+-{g['return_std']:.1f} / "
            f"{e['return_mean']:.1f}+-{e['return_std']:.1f} (gymnasium / envpool)",
            flush=True,
        )
        out[name] = row
    return out


def _raw_rate(name, num_envs, unroll, repeats):
    # envpool's own rate: uniform random actions through its XLA step in a jitted scan.
    import jax
    import jax.numpy as jnp

    from cimppo_jax.envpool.envs import make_pool, pool_spec

    spec = pool_spec(name)
    pool = make_pool(name, num_envs, list(range(num_envs)))
    pool.async_reset()
    pool.recv()
    handle, _, _, step = pool.xla()
    low, high = jnp.asarray(spec.action_low), jnp.asarray(spec.action_high)

    @jax.jit
    def run(handle, key):
        def body(h, k):
            a = jax.random.uniform(k, (num_envs, spec.action_dim), minval=low, maxval=high)
            h, (obs, *_) = step(h, a)
            return h, obs[0, 0]

        return jax.lax.scan(body, handle, jax.random.split(key, unroll))

    handle, _ = run(handle, jax.random.PRNGKey(0))
    jax.block_until_ready(handle)
    t0 = time.perf_counter()
    for i in range(repeats):
        handle, last = run(handle, jax.random.PRNGKey(i + 1))
    jax.block_until_ready(last)
    dt = time.perf_counter() - t0
    pool.close()
    return num_envs * unroll * repeats / dt


def _rollout_rate(backend, repeats):
    # The fused rollout alone (policy + envpool step in the jitted scan), no update.
    import jax

    from cimppo_jax.compat import training_jit
    from cimppo_jax.envpool.trainer import make_rollout

    state = backend.start_envs(backend.init_state())
    step = backend.pool.xla()[3]
    rollout = training_jit(make_rollout(backend.config, step, backend.spec, backend.num_rows))
    keys = state.learner.key
    carry, _, _ = rollout(state.learner.params, keys, backend._carry)
    jax.block_until_ready(carry.obs)
    t0 = time.perf_counter()
    for _ in range(repeats):
        carry, batch, _ = rollout(state.learner.params, keys, carry)
    jax.block_until_ready(batch.reward)
    dt = time.perf_counter() - t0
    backend.close()
    return repeats * backend.steps_per_update * backend.num_rows / dt


def _train_rate(backend, updates, repeats):
    state = backend.init_state()
    t0 = time.perf_counter()
    state, _ = backend.advance(state, updates)  # compiles (and for envpool: the pool)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        state, metrics = backend.advance(state, updates)
    dt = time.perf_counter() - t0
    backend.close()
    steps = updates * repeats * backend.steps_per_update * len(backend.seeds)
    return steps / dt, compile_s


def speed(args):
    from cimppo_jax.envpool.runner import EnvpoolBackend
    from cimppo_jax.envpool.trainer import envpool_config
    from cimppo_jax.gym.presets import make_config
    from cimppo_jax.gym.runner import GymBackend

    out = {}
    for name in args.envs:
        over = {k: v for k, v in (("num_envs", args.num_envs), ("unroll_length", args.unroll)) if v}
        gym_config = make_config("tuned", name, args.penalty, **over)
        config = envpool_config(gym_config)
        row = {"num_envs": config.num_envs, "unroll_length": config.unroll_length}
        row["raw_sps"] = _raw_rate(name, config.num_envs, config.unroll_length, args.repeats)
        row["rollout_sps"] = _rollout_rate(EnvpoolBackend(config, [0]), args.repeats)
        row["rollout_over_raw"] = row["rollout_sps"] / row["raw_sps"]
        backend = EnvpoolBackend(config, [0])
        row["envpool_train_sps"], row["envpool_compile_s"] = _train_rate(
            backend, args.updates, args.repeats
        )
        row["train_over_raw"] = row["envpool_train_sps"] / row["raw_sps"]
        if args.gym:
            row["gym_train_sps"], _ = _train_rate(
                GymBackend(gym_config, [0]), args.updates, args.repeats
            )
            row["envpool_over_gym"] = row["envpool_train_sps"] / row["gym_train_sps"]
        print(f"{name}: " + ", ".join(f"{k} {v:.3g}" for k, v in row.items()), flush=True)
        out[name] = row
    return out


def _ci(x):
    import numpy as np
    from scipy import stats

    x = np.asarray(x, np.float64).ravel()
    half = stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size)
    return {"mean": float(x.mean()), "ci95": [float(x.mean() - half), float(x.mean() + half)]}


def _transfer(config, gym_config, state, args):
    # The policy trained on envpool, evaluated deterministically on both envpool and
    # Gymnasium (--transfer episodes per seed): the same policy on the two ports.
    from cimppo_jax.envpool.runner import EnvpoolBackend
    from cimppo_jax.gym.trainer import GymTrainer

    seeds = list(range(args.seeds))
    params = state.learner.params
    pool_returns, _ = EnvpoolBackend(config, seeds).evaluate_episodes(params, args.transfer, 7)
    gym_returns, _ = GymTrainer(gym_config, seeds).evaluate(params, args.transfer, 7)
    row = {"episodes_per_seed": args.transfer}
    for label, returns in (("envpool", pool_returns), ("gymnasium", gym_returns)):
        row[label] = {"all_seeds": _ci(returns), "per_seed": [_ci(r) for r in returns]}
    print(
        "  same policy, {} episodes per seed: envpool {mean:.1f} {ci95}, ".format(
            args.transfer, **row["envpool"]["all_seeds"]
        )
        + "gymnasium {mean:.1f} {ci95}".format(**row["gymnasium"]["all_seeds"]),
        flush=True,
    )
    return row


def learn(args):
    import numpy as np

    from cimppo_jax.envpool.runner import run_envpool
    from cimppo_jax.envpool.trainer import envpool_config
    from cimppo_jax.gym.presets import make_config
    from cimppo_jax.runs.loop import RunOptions

    out = {}
    for name in args.envs:
        gym_config = make_config("tuned", name, args.penalty, total_steps=args.total_steps)
        config = envpool_config(gym_config)
        t0 = time.perf_counter()
        result = run_envpool(
            config,
            list(range(args.seeds)),
            out_dir=os.path.join(args.out, "learn", name),
            options=RunOptions(chunk_updates=args.chunk, progress=False),
        )
        wall = time.perf_counter() - t0
        final = np.asarray(result.final_eval["eval_return"]).tolist()
        out[name] = {
            "penalty": args.penalty,
            "total_steps": config.num_updates * config.steps_per_update,
            "seeds": args.seeds,
            "final_eval_return": final,
            "wall_s": wall,
        }
        print(f"{name}: final deterministic eval return per seed {final} ({wall:.0f} s)")
        if args.transfer:
            out[name]["transfer"] = _transfer(config, gym_config, result.state, args)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    p.add_argument("--out", required=True)
    p.add_argument("--sections", nargs="+", choices=SECTIONS, default=["fidelity", "speed"])
    p.add_argument("--envs", nargs="+", choices=CHECKED_TASKS, default=list(CHECKED_TASKS))
    p.add_argument("--episodes", type=int, default=20, help="fidelity: random episodes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-envs", type=int, default=None, help="speed: envs (default: tuned)")
    p.add_argument("--unroll", type=int, default=None, help="speed: unroll (default: tuned)")
    p.add_argument("--updates", type=int, default=1, help="speed: updates per timed chunk")
    p.add_argument("--repeats", type=int, default=2, help="speed: timed chunks")
    p.add_argument("--gym", action="store_true", help="speed: also time the host adapter")
    p.add_argument("--penalty", default="clip")
    p.add_argument("--seeds", type=int, default=2, help="learn: seeds")
    p.add_argument("--total-steps", type=int, default=None, help="learn: default the preset's")
    p.add_argument("--chunk", type=int, default=10, help="learn: updates per compiled chunk")
    p.add_argument(
        "--transfer",
        type=int,
        default=100,
        help="learn: episodes per seed of the trained policy on envpool and Gymnasium (0: none)",
    )
    args = p.parse_args(argv)
    avoid_cpu_scheduler_stall()
    from cimppo_jax.envpool.envs import require_envpool

    require_envpool()
    os.makedirs(args.out, exist_ok=True)
    for section in args.sections:
        load = os.getloadavg()
        result = {"load_before": load, **globals()[section](args), "load_after": os.getloadavg()}
        with open(os.path.join(args.out, f"{section}.json"), "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
