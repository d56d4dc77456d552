"""Section ``host``: the Gymnasium host adapter (:mod:`cimppo_jax.gym`) against its vector env."""

from __future__ import annotations

import importlib
import time

import jax
import numpy as np

from experiments.bench import table as t
from experiments.bench.configs import HOST_PENALTY, HOST_PRESET, host_config
from experiments.bench.section import Context, Section
from experiments.bench.settings import Sizes
from experiments.bench.stats import compare, median, target_row
from experiments.bench.timing import Program, interleaved, log, with_cpu

HOST_NEEDS = (
    "cimppo_jax.gym.presets.make_config",
    "cimppo_jax.gym.trainer.GymTrainer",
    "cimppo_jax.gym.envs.make_vector_env",
)
TARGET_VS_RAW = 0.7


def host_unavailable() -> str | None:
    """Why the host section cannot run here, or ``None`` if it can."""
    for path in HOST_NEEDS:
        module, _, attr = path.rpartition(".")
        try:
            mod = importlib.import_module(module)
        except Exception as e:  # noqa: BLE001 - any import failure means "not available"
            return f"cannot import {module} ({type(e).__name__}: {e})"
        if not hasattr(mod, attr):
            return f"{module} has no {attr!r}"
    return None


class _TimedStep:
    """Wraps a vector env's ``step`` to add up the time spent in it."""

    def __init__(self, step):
        self.step, self.seconds = step, 0.0

    def __call__(self, action):
        t0 = time.perf_counter()
        try:
            return self.step(action)
        finally:
            self.seconds += time.perf_counter() - t0


class HostTrain(Program):
    """One host-adapter training step per call (``GymTrainer.collect`` then its update,
    waited for), as its ``train_step`` runs it; one seed."""

    memory = None

    def __init__(self, config):
        from cimppo_jax.gym.trainer import GymTrainer

        super().__init__()
        self.trainer = GymTrainer(config, seeds=[0])
        self.state = self.trainer.init_state()
        self.steps_per_call = config.num_envs * config.unroll_length
        t0 = time.perf_counter()
        jax.block_until_ready(self._call())  # compiles the policy and the update
        self.compile_s = time.perf_counter() - t0

    def _call(self):
        state, batch, episodes = self.trainer.collect(self.state)
        self.state, metrics = self.trainer.update(state, batch, episodes)
        return self.state, metrics

    def close(self):
        self.trainer.close()


def host_measure(config, repeats: int) -> dict:
    """Host-adapter training steps/s against the raw vector env, with the time split.

    Training: ``GymTrainer.collect`` then ``GymTrainer.update`` (waited for), as its
    ``train_step`` does. Raw: a second vector env of the same kind and size, stepped
    ``unroll_length`` times with uniform random actions. The two alternate; the env's
    ``step`` inside training is timed too, so a training step splits into env stepping,
    the rest of the collection (policy inference and host bookkeeping) and the update.
    """
    from cimppo_jax.gym.envs import make_vector_env
    from cimppo_jax.gym.trainer import GymTrainer

    n, steps = config.num_envs, config.unroll_length
    raw_envs = make_vector_env(config.env, n, config.vector, config.max_episode_steps)
    trainer = GymTrainer(config, seeds=[0])
    try:
        raw_envs.reset(seed=12345)
        space = raw_envs.action_space
        rng = np.random.default_rng(0)

        def raw() -> float:
            t0 = time.perf_counter()
            for _ in range(steps):
                raw_envs.step(rng.uniform(space.low, space.high).astype(space.dtype))
            return n * steps / (time.perf_counter() - t0)

        box = {"state": trainer.init_state(), "split": []}
        compile_s = {}

        def train_round() -> float:
            if trainer.envs is not None and not isinstance(trainer.envs.step, _TimedStep):
                trainer.envs.step = _TimedStep(trainer.envs.step)
            t0 = time.perf_counter()
            state, batch, episodes = trainer.collect(box["state"])
            t1 = time.perf_counter()
            box["state"], _ = jax.block_until_ready(trainer.update(state, batch, episodes))
            t2 = time.perf_counter()
            step = trainer.envs.step
            env_s = step.seconds if isinstance(step, _TimedStep) else float("nan")
            if isinstance(step, _TimedStep):
                step.seconds = 0.0
            box["split"].append((env_s, t1 - t0 - env_s, t2 - t1))
            if not compile_s:  # the first round compiles the policy and the update
                compile_s["first_round_s"] = t2 - t0
            return n * steps / (t2 - t0)

        cpu = {"train": [], "raw_env": []}
        sps = interleaved(
            {
                "train": with_cpu(train_round, cpu["train"]),
                "raw_env": with_cpu(raw, cpu["raw_env"]),
            },
            repeats,
        )
    finally:
        raw_envs.close()
        trainer.close()
    split = box["split"][-repeats:]
    env_s, rest_s, update_s = (median([x[i] for x in split]) for i in range(3))
    total = env_s + rest_s + update_s
    p = config.ppo
    return {
        "config": {
            "preset": HOST_PRESET,
            "penalty": HOST_PENALTY,
            "num_envs": n,
            "unroll_length": steps,
            "vector": config.vector,
            "num_epochs": p.num_epochs,
            "num_minibatches": p.num_minibatches,
            "minibatch_size": n * steps // p.num_minibatches,
            "host_policy": trainer.host_policy,
        },
        "runs": {
            "train": {
                "steps_per_s": median(sps["train"]),
                "steps_per_s_repeats": sps["train"],
                **compile_s,
            },
            "raw_env": {
                "steps_per_s": median(sps["raw_env"]),
                "steps_per_s_repeats": sps["raw_env"],
            },
        },
        "train_vs_raw_env": compare(
            sps["train"],
            sps["raw_env"],
            b_name="raw_env",
            ratio_key="ratio_vs_limit",
            target=TARGET_VS_RAW,
            target_text=f"ratio_vs_limit >= {TARGET_VS_RAW:g}",
            cpu=tuple([n * steps / c for c in cpu[k][-repeats:]] for k in ("train", "raw_env")),
        ),
        "time_split_per_update": {
            "env_stepping_s": env_s,
            "policy_and_host_s": rest_s,
            "update_s": update_s,
            "env_share": env_s / total,
            "policy_and_host_share": rest_s / total,
            "update_share": update_s / total,
            "method": "medians over the timed rounds: the env's step timed inside collect; "
            "the rest of collect is policy inference (host_policy "
            f"{trainer.host_policy!r}) and host bookkeeping; the update is waited for",
        },
    }


def measure(sizes: Sizes, ctx: Context | None = None) -> dict:
    """Host-adapter training against its raw vector env, per task of ``sizes.host_envs``."""
    reason = host_unavailable()
    if reason is not None:
        log(f"host: skipped ({reason})")
        return {"skipped": reason}
    out = {}
    for name in sizes.host_envs:
        config = host_config(name, sizes.host_unroll.get(name))
        log(
            f"host {name}: {HOST_PRESET} preset, {config.num_envs} envs x "
            f"{config.unroll_length} steps ({config.vector}), {config.ppo.num_epochs} epochs x "
            f"{config.ppo.num_minibatches}"
        )
        out[name] = host_measure(config, sizes.host_repeats)
        c, ts = out[name]["train_vs_raw_env"], out[name]["time_split_per_update"]
        log(
            f"  train {c['steps_per_s']:.0f}, raw env {c['raw_env_steps_per_s']:.0f} steps/s "
            f"(x{c['ratio_vs_limit']:.2f}); env {ts['env_share']:.0%}, policy+host "
            f"{ts['policy_and_host_share']:.0%}, update {ts['update_share']:.0%}"
        )
    return out


def targets(data: dict) -> list[dict]:
    name = f"host training >= {TARGET_VS_RAW:g}x raw vector env"
    if "skipped" in data:
        return [{"target": name, "value": None, "met": None, "note": data["skipped"]}]
    return [
        target_row(f"{name} ({env})", r["train_vs_raw_env"], "ratio_vs_limit")
        for env, r in data.items()
    ]


def report(data: dict, results: dict) -> list:
    heading = t.Heading("4. Host adapter (Gymnasium)")
    if "skipped" in data:
        return [heading, f"Skipped: {data['skipped']}"]
    split = "time_split_per_update"
    columns = [
        t.Column("env", "label"),
        t.Column(
            "envs x unroll (vector)",
            ("config.num_envs", "config.unroll_length", "config.vector"),
            template="{} x {} ({})",
        ),
        t.Column("train steps/s", "train_vs_raw_env.steps_per_s", t.rate),
        t.Column("raw vector env steps/s", "train_vs_raw_env.raw_env_steps_per_s", t.rate),
        t.Column("train / raw", "train_vs_raw_env.ratio_vs_limit", t.ratio),
        t.Column(
            "per update: env / policy+host / update (s)",
            tuple(f"{split}.{k}" for k in ("env_stepping_s", "policy_and_host_s", "update_s")),
            t.num(".2f"),
        ),
    ]
    presets = {r["config"].get("preset", HOST_PRESET) for r in data.values()}
    penalties = {r["config"].get("penalty", HOST_PENALTY) for r in data.values()}
    # runs before the NumPy policy recorded none: they made one jitted call per env step
    policies = {r["config"].get("host_policy", "jax") for r in data.values()}
    return [
        heading,
        f"`{'`, `'.join(sorted(presets))}` preset, penalty {', '.join(sorted(penalties))}, "
        f"host policy {', '.join(sorted(policies))}; per update: medians of env stepping "
        "(timed inside collection), the rest of collection (policy inference, host "
        "bookkeeping) and the update.",
        t.Table(columns, t.labelled(data)),
    ]


SECTION = Section("host", measure, report, targets, shares_programs=False)
