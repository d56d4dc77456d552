"""How CIM's kernel, alpha and square root change learning on a small Brax task.

    python -m experiments.cim_ablation [--out runs/cim_ablation.json]

Trains inverted_pendulum briefly (128 envs x 16 steps, 50 updates, 2 seeds vmapped; the
setting of the trainer's learning test) with Clip-PPO and with CIM-PPO variants, and
prints the mean episode return of the last 5 updates and the mean approx KL per update.
"""

from __future__ import annotations

import argparse
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from cimppo_jax import PenaltyConfig
from cimppo_jax.brax.trainer import TrainConfig, train
from cimppo_jax.compat import training_jit
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig

VARIANTS = {
    "clip": PenaltyConfig(penalty="clip"),
    "cim gaussian alpha=1": PenaltyConfig(penalty="cim", kernel="gaussian"),
    "cim triangular alpha=1": PenaltyConfig(penalty="cim", kernel="triangular"),
    "cim triangular alpha=1 squared": PenaltyConfig(
        penalty="cim", kernel="triangular", squared=True
    ),
    "cim triangular alpha=0.1": PenaltyConfig(penalty="cim", kernel="triangular", alpha=0.1),
}


def config_for(penalty: PenaltyConfig) -> TrainConfig:
    return TrainConfig(
        env="inverted_pendulum",
        num_envs=128,
        unroll_length=16,
        total_steps=128 * 16 * 50,
        max_episode_steps=200,
        num_eval_episodes=8,
        ppo=PPOConfig(
            num_minibatches=4,
            num_epochs=4,
            network=NetworkConfig(actor_widths=(32, 32), critic_widths=(32, 32)),
        ),
        hparams=Hyperparams(gamma=0.97, actor_lr=1e-3, critic_lr=1e-3, penalty=penalty),
    )


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m experiments.cim_ablation", allow_abbrev=False)
    p.add_argument("--out", default="runs/cim_ablation.json")
    p.add_argument("--seeds", type=int, default=2)
    args = p.parse_args(argv)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(args.seeds)])
    results = {}
    for name, penalty in VARIANTS.items():
        _, m = training_jit(jax.vmap(train, in_axes=(None, 0)))(config_for(penalty), keys)
        ret = np.asarray(m["episode_return"])
        results[name] = {
            "last5_return_per_seed": np.nanmean(ret[:, -5:], axis=1).round(1).tolist(),
            "mean_approx_kl": float(np.mean(m["approx_kl"])),
        }
        print(
            f"{name:<32} last-5 return {results[name]['last5_return_per_seed']}  "
            f"approx KL {results[name]['mean_approx_kl']:.2e}",
            flush=True,
        )
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(results, f, indent=2)
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
