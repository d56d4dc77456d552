"""Run under XLA_FLAGS=--xla_force_host_platform_device_count=4 by tests/test_parallel.py.

Trains one tiny config on 1, 2 (seeds split) and 4 (envs split) forced CPU devices, checks a
checkpoint written on 4 devices resumes on 1, and prints a JSON report.
"""

import json
import sys

import jax
import numpy as np

from cimppo_jax import PenaltyConfig
from cimppo_jax.brax.runner import BraxBackend, run_brax
from cimppo_jax.brax.trainer import TrainConfig
from cimppo_jax.compat import avoid_cpu_scheduler_stall
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.runs import RunOptions, read_rows

avoid_cpu_scheduler_stall()  # before jax computes anything (imports start no backend)

out_dir = sys.argv[1]
config = TrainConfig(
    env="inverted_pendulum",
    # blocks of 8 rows (4 envs of each seed): with envs split over 4 devices, every device
    # steps its own share of each block
    env_block=8,
    num_envs=16,
    unroll_length=8,
    total_steps=16 * 8 * 4,
    max_episode_steps=50,
    num_eval_episodes=4,
    ppo=PPOConfig(
        num_minibatches=2,
        num_epochs=2,
        normalize_reward=True,
        network=NetworkConfig(actor_widths=(16,), critic_widths=(16,)),
    ),
    hparams=Hyperparams(
        gamma=0.97, actor_lr=1e-3, critic_lr=1e-3, penalty=PenaltyConfig(penalty="kl")
    ),
)
report = {"num_devices": len(jax.devices())}


def train(devices, placement="envs", updates=3):
    backend = BraxBackend(config, [0, 1], devices=devices, placement=placement)
    state = backend.init_state()
    history = []
    for _ in range(updates):  # chunks of one update: the program run_brax uses below
        state, metrics = backend.advance(state, 1)
        history.append(metrics)
    metrics = {k: np.concatenate([m[k] for m in history], axis=-1) for k in history[0]}
    return backend, state, metrics


def max_rel(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.max(np.abs(a - b) / (np.abs(b) + 1e-6)))


_, ref_state, ref_metrics = train(1)
ref_params = jax.tree.leaves(ref_state.learner.params)
# Two devices are tested with seeds placement (and with envs placement by the two-process
# test, tests/test_distributed.py); each further run here is two more compiles.
for devices, placement in [(4, "envs"), (2, "seeds")]:
    _, state, metrics = train(devices, placement)
    params = state.learner.params
    leaves = jax.tree.leaves(params)
    same_everywhere = (
        all(
            leaf.sharding.is_fully_replicated
            and all(
                np.array_equal(s.data, leaf.addressable_shards[0].data)
                for s in leaf.addressable_shards
            )
            for leaf in leaves
        )
        if placement == "envs"
        else None
    )
    env_leaf = jax.tree.leaves(state.env_state)[0]
    report[f"{devices}-{placement}"] = {
        "params_max_rel": max(max_rel(a, b) for a, b in zip(leaves, ref_params, strict=True)),
        "metrics_max_rel": max(
            max_rel(metrics[k], ref_metrics[k])
            for k in ("policy_loss", "value_loss", "approx_kl", "beta", "kl_after_update")
        ),
        "params_identical_on_every_device": same_everywhere,
        "env_state_devices": len(env_leaf.sharding.device_set),
        "env_state_shard_shape": list(env_leaf.addressable_shards[0].data.shape),
    }

errors = {}
for devices, placement in [(3, "envs"), (5, "envs"), (4, "seeds")]:
    try:
        BraxBackend(config, [0, 1], devices=devices, placement=placement)
        errors[f"{devices}-{placement}"] = None
    except ValueError as e:
        errors[f"{devices}-{placement}"] = str(e)
report["errors"] = errors


def rows(path):
    return [{k: v for k, v in r.items() if k not in ("sps", "wall_time")} for r in read_rows(path)]


opts = dict(chunk_updates=1, eval_every=2, progress=False)
run_brax(config, [0, 1], out_dir=f"{out_dir}/whole", devices=1, options=RunOptions(**opts))
run_brax(
    config, [0, 1], out_dir=f"{out_dir}/split", devices=4, options=RunOptions(stop_after=2, **opts)
)
run_brax(
    config, [0, 1], out_dir=f"{out_dir}/split", devices=1, resume=True, options=RunOptions(**opts)
)
whole, split = rows(f"{out_dir}/whole/metrics.csv"), rows(f"{out_dir}/split/metrics.csv")
numeric = [k for k in whole[0] if k not in ("env", "penalty", "kernel")]
report["resume_4_to_1"] = {
    "rows": [len(whole), len(split)],
    "same_keys": [(r["seed"], r["update"]) for r in whole]
    == [(r["seed"], r["update"]) for r in split],
    "max_rel": max(
        max_rel(float(a[k]), float(b[k]))
        for a, b in zip(whole, split, strict=True)
        for k in numeric
        if a[k] not in ("", None)
    ),
}
print("REPORT " + json.dumps(report))
