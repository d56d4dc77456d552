"""Section ``backends``: Brax's physics backends, env stepping timed per preset env.

For every env of the Brax presets (``cimppo_jax/brax/presets.py``, plus ``hopper``), the
training env (:func:`cimppo_jax.brax.trainer.make_env`: vmapped, time limit, auto-reset)
is stepped with uniform random actions in ``[-1, 1]`` on each backend of
:data:`TIMED_BACKENDS`, ``steps`` steps of ``num_envs`` envs per call (a ``lax.scan``, the state
donated), the backends interleaved. Env stepping is what the backend changes; the policy
and the update cost the same on any backend, so the ranking carries over to training.
A backend that cannot build or step an env is recorded with its error, not raised.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from experiments.bench import table as t
from experiments.bench.memory import memory_stats
from experiments.bench.section import Context, Section
from experiments.bench.settings import Sizes
from experiments.bench.stats import median, pair_ratios
from experiments.bench.timing import Program, compile_ahead, interleaved, log, summary

TIMED_BACKENDS = ("generalized", "positional", "mjx")
EXTRA_ENVS = ("hopper",)  # not a preset, but a common locomotion benchmark


def preset_envs() -> tuple:
    """The envs of ``cimppo_jax/brax/presets.py`` and :data:`EXTRA_ENVS` that Brax has."""
    from cimppo_jax.brax.presets import PRESETS
    from cimppo_jax.brax.trainer import brax_env_names

    have = set(brax_env_names())
    return tuple(e for e in (*PRESETS, *EXTRA_ENVS) if e in have)


def preset_num_envs(env: str) -> int:
    from cimppo_jax.brax.presets import _DEFAULT, PRESETS

    return PRESETS.get(env, _DEFAULT)["num_envs"]


class EnvSteps(Program):
    """``steps`` random-action steps of ``num_envs`` training envs of one backend per call,
    in blocks of ``env_block`` rows (``None``: the trainer's default; 0: unblocked)."""

    def __init__(
        self,
        env_name: str,
        backend: str,
        num_envs: int,
        steps: int,
        seed: int = 0,
        env_block: int | None = None,
    ):
        super().__init__()
        from cimppo_jax.brax.blocking import default_env_block
        from cimppo_jax.brax.trainer import make_env

        if env_block is None:  # stepped as the trainer steps it
            env_block = default_env_block(env_name, backend)
        env = make_env(env_name, backend, 1000, 1, env_block)
        size = env.action_size

        def chunk(state, key):
            def body(carry, _):
                state, key = carry
                key, sub = jax.random.split(key)
                action = jax.random.uniform(sub, (num_envs, size), minval=-1.0, maxval=1.0)
                state = env.step(state, action)
                return (state, key), jnp.sum(state.reward)

            (state, key), rewards = jax.lax.scan(body, (state, key), None, length=steps)
            return state, key, jnp.sum(rewards)

        key = jax.random.PRNGKey(seed)
        self.state = jax.jit(env.reset)(jax.random.split(key, num_envs))
        self.key = key
        self.compiled, self.compile_s = compile_ahead(chunk, self.state, key, donate=(0,))
        self.memory = memory_stats(self.compiled)
        self.steps_per_call = num_envs * steps

    def _call(self):
        self.state, self.key, total = self.compiled(self.state, self.key)
        return total


def _one_env(env: str, sizes: Sizes) -> dict:
    num_envs = sizes.backend_num_envs or preset_num_envs(env)
    progs, errors = {}, {}
    for backend in sizes.backends:
        try:
            progs[backend] = EnvSteps(env, backend, num_envs, sizes.backend_steps)
            log(f"  {env} {backend}: compile {progs[backend].compile_s:.1f} s")
        except Exception as e:  # noqa: BLE001 - a backend that cannot run this env is a result
            errors[backend] = f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"
            log(f"  {env} {backend}: failed ({errors[backend]})")
    sps = interleaved({b: p.run for b, p in progs.items()}, sizes.backend_repeats)
    runs = {b: summary(sps[b], progs[b]) for b in progs}
    fastest = max(runs, key=lambda b: runs[b]["steps_per_s"]) if runs else None
    for b in runs:  # each backend against the fastest, pair by pair
        runs[b]["ratio_vs_fastest"] = median(pair_ratios(sps[b], sps[fastest]))
    for b, err in errors.items():
        runs[b] = {"error": err}
    progs.clear()  # free the compiled programs and env states before the next env
    return {
        "num_envs": num_envs,
        "steps_per_call": sizes.backend_steps,
        "runs": runs,
        "fastest": fastest,
    }


def measure(sizes: Sizes, ctx: Context | None = None) -> dict:
    """Env steps/s and compile time of every backend, per preset env."""
    envs = sizes.backend_envs or preset_envs()
    out = {}
    for env in envs:
        log(f"backends {env}: {', '.join(sizes.backends)}")
        out[env] = _one_env(env, sizes)
        r = out[env]["runs"]
        log(
            f"  {env}: "
            + ", ".join(
                f"{b} {r[b]['steps_per_s']:.0f}" if "steps_per_s" in r[b] else f"{b} failed"
                for b in sizes.backends
            )
            + " steps/s"
        )
    return out


def report(data: dict, results: dict) -> list:
    backends = [b for b in TIMED_BACKENDS if any(b in r["runs"] for r in data.values())]
    columns = [
        t.Column("env", "label"),
        t.Column("envs x steps", ("num_envs", "steps_per_call"), template="{} x {}"),
    ]
    for b in backends:
        columns.append(
            t.Column(
                f"{b}: steps/s (vs fastest, compile s)",
                lambda row, b=b: _parts(row, b),
                template="{} ({}, {})",
            )
        )
    columns.append(t.Column("fastest", "fastest"))
    errors = [
        f"`{env}` on `{b}` failed: {run['error']}"
        for env, r in data.items()
        for b, run in r["runs"].items()
        if "error" in run
    ]
    return [
        t.Heading("5. Brax physics backends (env stepping, random actions)"),
        "Training env (vmapped, time limit, auto-reset) stepped with uniform random actions; "
        "vs fastest: median of pair-by-pair ratios to the fastest backend of the env; "
        "compile: `lower + compile` of the stepping program.",
        t.Table(columns, t.labelled(data)),
        *errors,
    ]


def _parts(row, backend):
    run = row["runs"].get(backend)
    if run is None:
        return "-", "-", "-"
    if "error" in run:
        return "failed", "-", "-"
    return t.rate(run["steps_per_s"]), t.ratio(run["ratio_vs_fastest"]), t.seconds(run["compile_s"])


SECTION = Section("backends", measure, report, shares_programs=False)
