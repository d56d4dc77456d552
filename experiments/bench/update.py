"""Section ``update``: the PPO update alone, beside its FLOP floor and its env's time.

For each preset's update shapes (Brax's published ``inverted_pendulum`` 2048 x 5; the
``tuned`` presets of the four Box2D tasks as the envpool trainer runs them, one row and a
grid of rows vmapped in one program), the real :func:`cimppo_jax.ppo.update.make_update`,
compiled, on a synthetic batch of the right shapes: one whole update, and one minibatch
step (the update over its ``epochs x minibatches`` Adam steps). Beside them: the FLOP
floor (the update's matmul FLOPs at the ``jnp.dot`` rate measured in the same rounds) and
the env's time for the same batch (Brax: the fused rollout alone; envpool: its raw
stepping), so ``env / (env + update)`` bounds what training can reach against the env.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp

from cimppo_jax.ppo.agent import make_network
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.update import Transition, init_learner, make_update
from experiments.bench import configs
from experiments.bench import table as t
from experiments.bench.flops import Matmul, matmul_flops
from experiments.bench.memory import memory_stats
from experiments.bench.programs import RolloutOnly, cached
from experiments.bench.section import Context, Section
from experiments.bench.settings import Setting, Sizes
from experiments.bench.stats import median, pair_ratios, target_row
from experiments.bench.timing import Program, compile_ahead, interleaved, log
from experiments.bench.training import (
    TARGET_VS_HOST,
    TARGET_VS_RAW,
    RawEnvpool,
    envpool_available,
    measure_training,
    measure_versus_host,
)

# (observation size, action size); envpool's ports have Gymnasium's spaces.
SPACES = {
    "inverted_pendulum": (4, 1),
    "Pendulum-v1": (3, 1),
    "LunarLanderContinuous-v3": (8, 2),
    "BipedalWalker-v3": (24, 4),
    "BipedalWalkerHardcore-v3": (24, 4),
}
TARGET_COMPILE = 2.0  # a grid program's compile time over one row's


@dataclasses.dataclass(frozen=True)
class UpdateShape:
    """One update as a trainer runs it.

    ``rows`` updates vmapped in one program (a grid: the hyper-parameters stacked too);
    ``masked``: the batch has ``valid`` (envpool's reset steps); ``carries_policy``: the
    batch has the rollout's log-probabilities, Gaussian and values (Brax), else the update
    recomputes them (envpool).
    """

    label: str
    env: str
    num_envs: int
    unroll_length: int
    ppo: PPOConfig
    hparams: Hyperparams
    rows: int = 1
    masked: bool = False
    carries_policy: bool = False
    setting: Setting | None = None  # the Brax setting whose rollout is timed beside

    @property
    def batch(self) -> int:
        return self.num_envs * self.unroll_length

    @property
    def sgd_steps(self) -> int:
        return self.ppo.num_epochs * self.ppo.num_minibatches

    def describe(self) -> dict:
        obs, act = SPACES[self.env]
        return {
            "env": self.env,
            "rows": self.rows,
            "num_envs": self.num_envs,
            "unroll_length": self.unroll_length,
            "obs_size": obs,
            "action_size": act,
            "num_epochs": self.ppo.num_epochs,
            "num_minibatches": self.ppo.num_minibatches,
            "minibatch_size": self.batch // self.ppo.num_minibatches,
            "sgd_steps": self.sgd_steps,
            "actor_widths": list(self.ppo.network.actor_widths),
            "critic_widths": list(self.ppo.network.critic_widths),
            "masked": self.masked,
            "carries_policy": self.carries_policy,
        }


def brax_shape(s: Setting) -> UpdateShape:
    config = configs.train_config(s)
    return UpdateShape(
        f"brax {s.env} {s.num_envs}x{s.unroll_length}",
        s.env,
        s.num_envs,
        s.unroll_length,
        config.ppo,
        config.hparams,
        carries_policy=True,
        setting=s,
    )


def envpool_shape(env: str, rows: int, unroll_length: int | None) -> UpdateShape:
    """The ``tuned`` preset's update of ``env`` (a shorter unroll keeps its minibatches)."""
    config = configs.host_config(env, unroll_length)
    label = f"envpool {env} {config.num_envs}x{config.unroll_length}" + (
        f" x{rows} rows" if rows > 1 else ""
    )
    return UpdateShape(
        label,
        env,
        config.num_envs,
        config.unroll_length,
        config.ppo,
        config.hparams,
        rows=rows,
        masked=True,
    )


def update_shapes(sizes: Sizes) -> list[UpdateShape]:
    shapes = [brax_shape(s) for s in sizes.update_brax]
    for env in sizes.update_envs:
        shapes += [envpool_shape(env, r, sizes.update_unroll) for r in sizes.update_rows]
    return shapes


def synthetic_batch(shape: UpdateShape, key) -> Transition:
    """A batch ``[T, N, ...]`` of the shape's sizes: Gaussian observations, actions and
    rewards, episodes ending at about 1 step in 100, 1 step in 100 masked."""
    obs_size, act = SPACES[shape.env]
    t_, n = shape.unroll_length, shape.num_envs
    k = jax.random.split(key, 6)
    ends = lambda key: (jax.random.uniform(key, (t_, n)) < 0.01).astype(jnp.float32)
    batch = Transition(
        obs=jax.random.normal(k[0], (t_, n, obs_size)),
        action=jax.random.normal(k[1], (t_, n, act)),
        reward=jax.random.normal(k[2], (t_, n)),
        terminated=ends(k[3]),
        truncated=ends(k[4]),
        next_obs=jax.random.normal(k[5], (t_, n, obs_size)),
    )
    if shape.masked:
        batch = batch.replace(valid=1.0 - ends(jax.random.fold_in(key, 1)))
    if shape.carries_policy:
        batch = batch.replace(
            log_prob=-jnp.ones((t_, n)),
            mean=jnp.zeros((t_, n, act)),
            std=jnp.ones((t_, n, act)),
            value=jnp.zeros((t_, n)),
        )
    return batch


def _stack(tree, rows: int):
    return jax.tree.map(lambda x: jnp.stack([x] * rows), tree)


class UpdateProgram(Program):
    """``make_update`` of one shape, compiled; one call is one update (of every row).

    ``steps_per_call`` is the update's env steps (``rows x batch``), so its rate compares
    with the env's. ``matmul_flops``: :func:`flops.matmul_flops` of the whole call.
    """

    def __init__(self, shape: UpdateShape, seed: int = 0, **update_kwargs):
        super().__init__()
        obs_size, act = SPACES[shape.env]
        network = make_network(shape.ppo, act)
        update = make_update(network, shape.ppo, **update_kwargs)
        hparams = jax.tree.map(jnp.asarray, shape.hparams)
        key = jax.random.PRNGKey(seed)
        learner = init_learner(
            network, shape.ppo, hparams, obs_size, key, num_envs=shape.num_envs, num_updates=100
        )
        batch = synthetic_batch(shape, jax.random.fold_in(key, 1))
        if shape.rows > 1:  # as the envpool trainer's grid: every argument has a row axis
            learner, batch, hparams = (_stack(x, shape.rows) for x in (learner, batch, hparams))
            update = jax.vmap(update)
        self.learner, self.batch, self.hparams = learner, batch, hparams
        self.matmul_flops, self.while_loops = matmul_flops(update, learner, batch, hparams)
        self.compiled, self.compile_s = compile_ahead(update, learner, batch, hparams, donate=(0,))
        self.memory = memory_stats(self.compiled)
        self.steps_per_call = shape.rows * shape.batch

    def _call(self):
        self.learner, metrics = self.compiled(self.learner, self.batch, self.hparams)
        return self.learner, metrics


def _env_program(shape: UpdateShape, sizes: Sizes, ctx: Context):
    """The env's program of ``shape`` and what it is, or ``(None, reason)``."""
    if shape.setting is not None:
        s = dataclasses.replace(shape.setting, train_steps=1)
        return cached(ctx.cache, ("rollout", s), lambda: RolloutOnly(s)), "fused rollout alone"
    if not envpool_available():
        return None, "envpool not installed"
    steps = min(sizes.update_env_steps, shape.unroll_length)
    return RawEnvpool(shape.env, shape.rows * shape.num_envs, steps), "envpool raw stepping"


def measure_shape(shape: UpdateShape, sizes: Sizes, ctx: Context, peak_size: int) -> dict:
    """One shape: update, env and ``jnp.dot`` interleaved, ``update_repeats`` rounds."""
    t0 = time.perf_counter()
    upd = UpdateProgram(shape)
    log(f"  compile {upd.compile_s:.1f} s")
    env, env_kind = _env_program(shape, sizes, ctx)
    mm = cached(ctx.cache, ("matmul", peak_size), lambda: Matmul(peak_size))
    progs = {"update": upd, "matmul": mm} | ({"env": env} if env is not None else {})
    r = sizes.update_repeats
    sps = interleaved({k: p.run for k, p in progs.items()}, r)
    if isinstance(env, RawEnvpool):
        env.close()
    update_s = upd.wall_s[-r:]
    floor_s = [upd.matmul_flops / rate for rate in sps["matmul"]]  # the same rounds
    out = {
        "shape": shape.describe(),
        "compile_s": upd.compile_s,
        "memory": upd.memory,
        "update_s": median(update_s),
        "update_cpu_s": median(upd.cpu_s[-r:]),
        "update_s_repeats": update_s,
        "step_s": median(update_s) / shape.sgd_steps,
        "matmul_flops_per_update": upd.matmul_flops,
        "matmul_peak_flops_per_s": median(sps["matmul"]),
        "floor_s": median(floor_s),
        "update_over_floor": median(pair_ratios(update_s, floor_s)),
        "method": "update: one compiled make_update call (all rows) on a synthetic batch; "
        "step = update / (epochs x minibatches); floor = the update's matmul FLOPs at the "
        "jnp.dot rate of the same round; all interleaved, medians of pairs",
    }
    if env is not None:
        # the env's time for the update's batch, from its rate in the same round
        env_s = [upd.steps_per_call / rate for rate in sps["env"]]
        out |= {
            "env": env_kind,
            "env_s": median(env_s),
            "update_over_env": median(pair_ratios(update_s, env_s)),
            "env_share_bound": median([e / (e + u) for e, u in zip(env_s, update_s, strict=True)]),
        }
    else:
        out["env"] = env_kind
    out["wall_s"] = time.perf_counter() - t0
    return out


def measure(sizes: Sizes, ctx: Context) -> dict:
    # the limits section's best jnp.dot size when it ran, else the largest
    peak = ctx.results.get("matmul_peak", {}).get("best_size", max(sizes.matmul_sizes))
    out = {}
    for shape in update_shapes(sizes):
        mb = shape.batch // shape.ppo.num_minibatches
        log(f"update {shape.label}: {shape.sgd_steps} Adam steps of {mb}")
        out[shape.label] = r = measure_shape(shape, sizes, ctx, peak)
        log(
            f"  update {r['update_s'] * 1e3:.0f} ms, step {r['step_s'] * 1e6:.0f} us, "
            f"{r['update_over_floor']:.1f}x its FLOP floor"
            + (f", env {r['env_s'] * 1e3:.0f} ms" if "env_s" in r else "")
        )
        if shape.env in sizes.update_train_envs and envpool_available():
            r["training"] = measure_training(shape.env, shape.rows, sizes)
            c = r["training"]["train_vs_raw"]
            log(f"  training {c['steps_per_s']:.0f} vs raw {c['raw_steps_per_s']:.0f} steps/s")
        host_row = shape.rows == 1 and shape.env in sizes.update_host_envs
        if host_row and envpool_available():
            r["versus_host"] = v = measure_versus_host(shape.env, sizes)
            if "skipped" in v:
                log(f"  against the host adapter: skipped ({v['skipped']})")
            else:
                c = v["train_vs_host"]
                # envpool training at best spends the update's time alone per batch
                host_s = shape.batch / c["host_steps_per_s"]
                v["bound_vs_host"] = host_s / r["update_s"]
                log(
                    f"  training {c['steps_per_s']:.0f} vs host {c['host_steps_per_s']:.0f} "
                    f"steps/s (x{c['ratio_vs_host']:.2f}; bound x{v['bound_vs_host']:.2f})"
                )
    return out


def _grid_pairs(data: dict):
    """``(env, one row, grid)`` for every env measured with one row and with a grid."""
    by_env = {}
    for r in data.values():
        by_env.setdefault(r["shape"]["env"], {})[r["shape"]["rows"]] = r
    for env, rows in by_env.items():
        if 1 in rows and len(rows) > 1:
            yield env, rows[1], rows[max(rows)]


def targets(data: dict) -> list[dict]:
    rows = []
    for label, r in data.items():
        if "training" in r:
            rows.append(
                target_row(
                    f"envpool training >= {TARGET_VS_RAW:g}x raw stepping ({label})",
                    r["training"]["train_vs_raw"],
                    "ratio_vs_raw",
                )
            )
    for label, r in data.items():
        if "train_vs_host" in r.get("versus_host", {}):
            rows.append(
                target_row(
                    f"envpool training >= {TARGET_VS_HOST:g}x the host adapter ({label})",
                    r["versus_host"]["train_vs_host"],
                    "ratio_vs_host",
                )
            )
    for env, one, grid in _grid_pairs(data):
        if "training" not in one or "training" not in grid:
            continue
        ratio = grid["training"]["compile_s"] / one["training"]["compile_s"]
        rows.append(
            {
                "target": f"{grid['shape']['rows']}-row envpool program compiles in <= "
                f"{TARGET_COMPILE:g}x one row ({env})",
                "value": ratio,
                "met": bool(ratio <= TARGET_COMPILE),
                "value_cpu_time": None,
                "met_cpu_time": None,
                "note": "the training chunk; a grid of entropy coefficients",
            }
        )
    return rows


def report(data: dict, results: dict) -> list:
    columns = [
        t.Column("update", "label"),
        t.Column(
            "Adam steps x minibatch",
            ("shape.sgd_steps", "shape.minibatch_size"),
            template="{} x {}",
        ),
        t.Column("update (ms)", "update_s", t.num(".1f", scale=1e3)),
        t.Column("step (us)", "step_s", t.num(".0f", scale=1e6)),
        t.Column("FLOP floor (ms)", "floor_s", t.num(".1f", scale=1e3)),
        t.Column("update / floor", "update_over_floor", t.num(".1f", "x")),
        t.Column("env for the batch (ms)", "env_s", t.num(".0f", scale=1e3)),
        t.Column("env / (env + update)", "env_share_bound", t.percent),
        t.Column("compile (s)", "compile_s", t.seconds),
    ]
    trained = [r for r in t.labelled(data) if "training" in r]
    train_cols = [
        t.Column("update", "label"),
        t.Column("training steps/s", "training.train_vs_raw.steps_per_s", t.rate),
        t.Column("raw envpool steps/s", "training.train_vs_raw.raw_steps_per_s", t.rate),
        t.with_cpu(
            "training / raw (CPU time)",
            "training.train_vs_raw.ratio_vs_raw",
            "training.train_vs_raw.cpu_ratio",
        ),
        t.Column("chunk compile (s)", "training.compile_s", t.seconds),
    ]
    training = [
        "envpool training (one chunk of one update, as `EnvpoolBackend` runs it; rows > 1: "
        "a grid of entropy coefficients) against raw stepping of as many envs, interleaved:",
        t.Table(train_cols, trained),
    ]
    hosted = [r for r in t.labelled(data) if "train_vs_host" in r.get("versus_host", {})]
    host_cols = [
        t.Column("update", "label"),
        t.Column("envpool training steps/s", "versus_host.train_vs_host.steps_per_s", t.rate),
        t.Column("host adapter steps/s", "versus_host.train_vs_host.host_steps_per_s", t.rate),
        t.with_cpu(
            "envpool / host (CPU time)",
            "versus_host.train_vs_host.ratio_vs_host",
            "versus_host.train_vs_host.cpu_ratio",
        ),
        t.Column("bound: host step / update", "versus_host.bound_vs_host", t.num(".2f", "x")),
    ]
    versus_host = [
        "envpool training against the Gymnasium host adapter at the same preset and sizes "
        "(one row, one step a call each), interleaved; the bound is what envpool would reach "
        "if its env stepping cost nothing (the host's step over the update above):",
        t.Table(host_cols, hosted),
    ]
    peak = {r.get("matmul_peak_flops_per_s") for r in data.values()}
    envs = sorted({r["env"] for r in data.values()})
    return [
        t.Heading("7. The update alone: its FLOP floor and its env"),
        "One compiled `make_update` call (every row of a grid, vmapped) on a synthetic batch "
        "of the preset's shapes; step = update / Adam steps; floor = the update's matmul "
        f"FLOPs at the `jnp.dot` rate of the same round (median {t.flops(median(list(peak)))}); "
        f"env: the time of the env for the same batch, interleaved ({', '.join(envs)}).",
        t.Table(columns, t.labelled(data)),
        *(training if trained else []),
        *(versus_host if hosted else []),
    ]


SECTION = Section("update", measure, report, targets)
