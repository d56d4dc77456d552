"""The condition under which jax 0.10's XLA CPU scheduler stalls: a seed-vmapped training
step (16 seeds x 64 envs, 64-wide layers) called again and again.

``python tests/scripts/scheduler_stall.py MODE CALLS``; MODE is ``library`` (compiled by
``cimppo_jax.compat.training_jit``), ``on`` or ``off`` (the scheduler option given
explicitly). Prints ``done <calls> <seconds>`` when every call has returned.
"""

import sys
import time

import jax

from cimppo_jax.compat import (
    SCHEDULER_OPTION,
    IncompatibleVersionsError,
    check_brax_backend,
    training_jit,
)
from cimppo_jax.ppo.brax_trainer import TrainConfig, init_train_state, make_train_step
from cimppo_jax.ppo.config import PPOConfig

mode, calls = sys.argv[1], int(sys.argv[2])
try:  # the stall was seen on Brax's generalized pipeline; mjx where that cannot load
    check_brax_backend("generalized")
    backend = "generalized"
except IncompatibleVersionsError:
    backend = "mjx"
config = TrainConfig(
    env="inverted_pendulum",
    backend=backend,
    num_envs=64,
    unroll_length=8,
    total_steps=64 * 8 * 1000,
    ppo=PPOConfig(num_minibatches=4, num_epochs=2),
)
step = make_train_step(config)
one_step = jax.vmap(lambda s: step(s, config.hparams))
if mode == "library":
    program = training_jit(one_step)
else:
    program = jax.jit(one_step, compiler_options={SCHEDULER_OPTION: mode == "on"})
state = jax.jit(jax.vmap(lambda k: init_train_state(config, k)))(
    jax.random.split(jax.random.PRNGKey(0), 16)
)
state, metrics = program(state)  # compiled here: not timed
jax.block_until_ready(metrics)
start = time.perf_counter()
for i in range(calls):
    state, metrics = program(state)
    jax.block_until_ready(metrics)
    print(f"call {i + 1} {time.perf_counter() - start:.1f}", flush=True)
print(f"done {calls} {time.perf_counter() - start:.1f}", flush=True)
