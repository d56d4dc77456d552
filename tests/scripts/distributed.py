"""One process of tests/test_distributed.py: a tiny run_brax on two devices.

``distributed.py PORT PROCESS_ID OUT``: process PROCESS_ID of a two-process
``jax.distributed`` job on localhost (one CPU device each, gloo collectives).
``distributed.py single OUT``: the same run in one process on two forced host devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=2`` set by the caller).

Either way the final parameters go to ``OUT/params-<process>.npz`` and the process prints
``DONE <process>`` when everything, shutdown included, is through.
"""

import os
import sys

import jax
import numpy as np

from cimppo_jax import PenaltyConfig
from cimppo_jax.brax.mesh import initialize_distributed, to_host
from cimppo_jax.brax.runner import run_brax
from cimppo_jax.brax.trainer import TrainConfig
from cimppo_jax.compat import avoid_cpu_scheduler_stall
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.runs import RunOptions

avoid_cpu_scheduler_stall()  # before jax computes anything (imports start no backend)

if os.environ.get("CIMPPO_TEST_JAX_CACHE"):
    jax.config.update("jax_compilation_cache_dir", os.environ["CIMPPO_TEST_JAX_CACHE"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

if sys.argv[1] == "single":
    out = sys.argv[2]
else:
    port, process_id, out = sys.argv[1:]
    initialize_distributed(f"127.0.0.1:{port}", 2, int(process_id))
assert len(jax.devices()) == 2, jax.devices()

#: updates of the run (one per chunk, so two checkpoints)
NUM_UPDATES = 2
config = TrainConfig(
    env="inverted_pendulum",
    num_envs=4,
    unroll_length=4,
    total_steps=4 * 4 * NUM_UPDATES,
    max_episode_steps=20,
    num_eval_episodes=2,
    ppo=PPOConfig(
        num_minibatches=2,
        num_epochs=1,
        normalize_reward=True,
        network=NetworkConfig(actor_widths=(8,), critic_widths=(8,)),
    ),
    hparams=Hyperparams(penalty=PenaltyConfig(penalty="kl")),
)
result = run_brax(
    config, [0], out_dir=out, options=RunOptions(chunk_updates=1, eval_every=0, progress=False)
)
assert result.updates_done == NUM_UPDATES, result.updates_done
params = to_host(result.state.learner.params)
leaves = {jax.tree_util.keystr(p): v for p, v in jax.tree_util.tree_leaves_with_path(params)}
np.savez(os.path.join(out, f"params-{jax.process_index()}.npz"), **leaves)
if jax.process_count() > 1:
    jax.distributed.shutdown()
print(f"DONE {jax.process_index()}", flush=True)
