"""The update section's whole training steps: envpool training against envpool's raw
stepping at the same env count, and against the Gymnasium host adapter at the same preset
(:mod:`experiments.bench.update` times the update alone beside them)."""

from __future__ import annotations

import time

import numpy as np

from experiments.bench import configs
from experiments.bench.memory import memory_stats
from experiments.bench.settings import Sizes
from experiments.bench.stats import compare
from experiments.bench.timing import Program, interleaved, log

TARGET_VS_RAW = 0.7  # envpool training against raw stepping (issue 31)
TARGET_VS_HOST = 5.0  # envpool training against the host adapter's, same preset (issue 31)


class RawEnvpool(Program):
    """envpool's raw stepping (uniform random actions, Python API) of ``num_envs`` envs,
    ``steps`` steps a call: the env's side of an envpool training step."""

    def __init__(self, env: str, num_envs: int, steps: int):
        from cimppo_jax.envpool.envs import make_pool

        super().__init__()
        self.pool = make_pool(env, num_envs, list(range(num_envs)))
        self.pool.reset()
        space = self.pool.action_space
        self.rng, self.low, self.high = np.random.default_rng(0), space.low, space.high
        self.steps, self.num_envs = steps, num_envs
        self.steps_per_call, self.compile_s, self.memory = num_envs * steps, None, None

    def _call(self):
        shape = (self.num_envs, *np.shape(self.low))
        for _ in range(self.steps):
            self.pool.step(self.rng.uniform(self.low, self.high, shape).astype(np.float32))

    def close(self):
        self.pool.close()


def envpool_available() -> bool:
    from cimppo_jax.envpool.envs import envpool_available

    return envpool_available()


class EnvpoolTrain(Program):
    """One envpool training step (rollout and update of every row) per call, as
    :class:`~cimppo_jax.envpool.runner.EnvpoolBackend` runs it; ``rows > 1`` is a grid of
    ``rows`` entropy coefficients (stacked hyper-parameters), one seed."""

    def __init__(self, env: str, rows: int, unroll_length: int | None):
        from cimppo_jax.envpool.runner import EnvpoolBackend
        from cimppo_jax.envpool.trainer import envpool_config

        super().__init__()
        config = envpool_config(configs.host_config(env, unroll_length))
        base = config.hparams.ent_coef
        grid = {"ent_coef": [base * (1 + i / rows) for i in range(rows)]} if rows > 1 else None
        self.backend = b = EnvpoolBackend(config, seeds=(0,), grid=grid)
        self.state = b.start_envs(b.init_state())
        chunk = b._chunk_of(1)
        t0 = time.perf_counter()
        self.compiled = chunk.lower(self.state, b._carry, b._hparams).compile()
        self.compile_s = time.perf_counter() - t0
        self.memory = memory_stats(self.compiled)
        self.steps_per_call = rows * config.num_envs * config.unroll_length

    def _call(self):
        b = self.backend
        self.state, b._carry, metrics = self.compiled(self.state, b._carry, b._hparams)
        return self.state, metrics

    def close(self):
        self.backend.close()


def _versus(train: Program, other: Program, name: str, target: float, repeats: int) -> dict:
    # ``train`` against ``other`` (both closed after), interleaved: :func:`compare`'s record
    # under ``ratio_vs_<name>``.
    try:
        sps = interleaved({"train": train.run, name: other.run}, repeats)
    finally:
        train.close()
        other.close()
    return compare(
        sps["train"],
        sps[name],
        b_name=name,
        ratio_key=f"ratio_vs_{name}",
        target=target,
        cpu=(train.cpu_rates(repeats), other.cpu_rates(repeats)),
    )


def measure_training(env: str, rows: int, sizes: Sizes) -> dict:
    """envpool training against raw stepping at the same env count, interleaved."""
    train = EnvpoolTrain(env, rows, sizes.update_unroll)
    log(f"  training chunk compile {train.compile_s:.1f} s")
    raw = RawEnvpool(env, train.steps_per_call // train.backend.config.unroll_length, 64)
    return {
        "compile_s": train.compile_s,
        "train_vs_raw": _versus(train, raw, "raw", TARGET_VS_RAW, sizes.update_train_repeats),
    }


def measure_versus_host(env: str, sizes: Sizes) -> dict:
    """envpool training against the host adapter's (:mod:`cimppo_jax.gym`) at the same
    preset and sizes, one row each, interleaved: the same update, the env stepped in the
    compiled program against on the host."""
    from experiments.bench.host import HostTrain, host_unavailable

    reason = host_unavailable()
    if reason is not None:
        return {"skipped": reason}
    train = EnvpoolTrain(env, 1, sizes.update_unroll)
    host = HostTrain(configs.host_config(env, sizes.update_unroll))
    return {
        "host_first_call_s": host.compile_s,
        "train_vs_host": _versus(train, host, "host", TARGET_VS_HOST, sizes.update_train_repeats),
    }
