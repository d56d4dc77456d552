"""Brax's own PPO trainer (``brax.training.agents.ppo.train``) as the fused section's reference.

Brax's code runs untouched; two shims, both installed only while it runs, adapt its
surroundings:

- :func:`device_put_replicated_shim`: Brax 0.14.2's trainer replicates its training state
  with ``jax.device_put_replicated``, which jax 0.10 removed (there is no
  ``jax.device_put_sharded`` either). A stand-in stacks one copy per device, the leading
  axis ``pmap`` expects.
- :func:`record_epoch_compile`: the ``jax`` that Brax's train module sees is a proxy whose
  ``pmap`` compiles ``training_epoch`` ahead of time on its first call, so Brax's compile
  time and memory are measured as ours are.
"""

from __future__ import annotations

import contextlib
import functools
import time
import types
import warnings
from collections.abc import Callable

import jax
import jax.numpy as jnp

from cimppo_jax.ppo.networks import ACTIVATIONS
from experiments.bench.memory import memory_stats
from experiments.bench.settings import NETS, PUBLISHED, Setting
from experiments.bench.stats import median
from experiments.bench.timing import summary


def _replicate(x, devices):
    """``jax.device_put_replicated``'s result for one process: a copy per device, stacked."""
    return jax.tree.map(lambda a: jnp.stack([a] * len(devices)), x)


@contextlib.contextmanager
def device_put_replicated_shim():
    """Provides ``jax.device_put_replicated`` while inside, if this jax lacks it.

    Why: Brax 0.14.2's PPO trainer calls it once to replicate its training state across
    ``pmap``'s devices, and jax 0.10 removed it. On a jax that still has it, nothing
    changes. On leaving, the stand-in is removed again, so nothing outside the Brax run
    sees it.
    """
    if hasattr(jax, "device_put_replicated"):  # the deprecation getattr raises when removed
        yield
        return
    jax.device_put_replicated = _replicate
    try:
        yield
    finally:
        del jax.device_put_replicated


class _JaxProxy(types.ModuleType):
    """``jax`` as Brax's train module sees it, with ``pmap`` swapped (see :func:`brax_ppo`)."""

    def __init__(self, pmap):
        super().__init__("jax")
        self.pmap = pmap

    def __getattr__(self, name):
        return getattr(jax, name)


@contextlib.contextmanager
def record_epoch_compile(module, record: dict):
    """Compiles Brax's ``training_epoch`` ahead of time, recording its cost and memory.

    Brax's train module builds ``training_epoch = jax.pmap(training_epoch, ...)`` and
    times each call. Inside this context, that one ``pmap`` is lowered and compiled
    explicitly on its first call (timed, like ours), and every call runs the compiled
    executable; nothing else changes. Every other ``jax`` attribute is the real one.
    """

    def pmap(fn, *args, **kwargs):
        mapped = jax.pmap(fn, *args, **kwargs)
        if getattr(fn, "__name__", "") != "training_epoch":
            return mapped
        cache = {}

        def call(*call_args):
            if "compiled" not in cache:
                t0 = time.perf_counter()
                cache["compiled"] = mapped.lower(*call_args).compile()
                record["compile_s"] = time.perf_counter() - t0
                record["memory"] = memory_stats(cache["compiled"])
            return cache["compiled"](*call_args)

        return call

    real = module.jax
    module.jax = _JaxProxy(pmap)
    try:
        yield
    finally:
        module.jax = real


def _environment(s: Setting):
    """``(env, wrap_env_fn)`` for Brax's trainer: a Brax env with Brax's wrappers, or a MuJoCo
    Playground env with Playground's own (``wrap_for_brax_training``, as Playground trains
    it), built with the MJX implementation our trainer steps."""
    from brax import envs

    from cimppo_jax.brax import playground
    from cimppo_jax.brax.trainer import is_playground_env

    if not is_playground_env(s.env):
        return envs.get_environment(s.env, backend=s.backend), None
    task = playground.check_name(s.env)
    env = playground.require().load(task, config_overrides={"impl": playground.IMPL})
    from mujoco_playground import wrapper

    return env, wrapper.wrap_for_brax_training


def ppo_network_factory(actor, critic, activation: str, init_noise_std: float = 1.0):
    """Brax PPO's ``network_factory`` for this project's networks: ``actor`` / ``critic``
    hidden widths, ``activation`` a name of :data:`~cimppo_jax.ppo.networks.ACTIVATIONS`, and
    an unsquashed Gaussian with a state-independent std, as ours (Brax's default is
    tanh-squashed with a state-dependent std)."""
    from brax.training.agents.ppo import networks as ppo_networks

    return functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=tuple(actor),
        value_hidden_layer_sizes=tuple(critic),
        activation=ACTIVATIONS[activation],
        distribution_type="normal",
        noise_std_type="log",
        init_noise_std=init_noise_std,
    )


def brax_ppo(s: Setting, repeats: int, between: Callable[[int], None], seed: int = 0) -> dict:
    """Runs Brax's PPO trainer at ``s``, timing ``repeats`` epochs of ``train_steps`` each.

    ``batch_size * num_minibatches == num_envs``, so one Brax training step is one unroll of
    ``num_envs x unroll_length``, the same as ours. ``num_evals = repeats + 2`` with
    ``run_evals=False`` gives ``repeats + 1`` epochs and no evaluation rollouts; the first
    epoch (which compiles) is a warm-up. The steps/s of an epoch is Brax's own
    ``training/sps``: its wall-clock timer around the epoch's (blocking) call.
    ``between(i)`` runs after timed epoch ``i`` (from Brax's ``progress_fn``), which is how
    our runs are interleaved with Brax's.
    """
    from brax.training.agents.ppo import train as ppo_train

    net = NETS[s.net]
    factory = ppo_network_factory(net.actor, net.critic, net.activation)
    env, wrap_env_fn = _environment(s)
    epochs = []  # (sps, walltime) per epoch
    cpu = {"mark": None, "epochs": []}  # process CPU time of each timed epoch

    def progress(step, metrics):
        now = time.process_time()
        if cpu["mark"] is not None:
            cpu["epochs"].append(now - cpu["mark"])
        epochs.append((float(metrics["training/sps"]), float(metrics["training/walltime"])))
        if len(epochs) >= 2:
            between(len(epochs) - 2)
        cpu["mark"] = time.process_time()

    record = {}
    p = PUBLISHED
    t0 = time.perf_counter()
    with (
        device_put_replicated_shim(),
        record_epoch_compile(ppo_train, record),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore")
        ppo_train.train(
            env,
            num_timesteps=s.steps_per_call * (repeats + 1),
            num_evals=repeats + 2,
            run_evals=False,
            num_envs=s.num_envs,
            batch_size=s.num_envs // s.num_minibatches,
            num_minibatches=s.num_minibatches,
            unroll_length=s.unroll_length,
            num_updates_per_batch=s.num_epochs,
            episode_length=s.episode_length,
            normalize_observations=True,
            network_factory=factory,
            wrap_env_fn=wrap_env_fn,
            progress_fn=progress,
            seed=seed,
            learning_rate=p["learning_rate"],
            entropy_cost=p["entropy_cost"],
            discounting=p["discounting"],
            gae_lambda=p["gae_lambda"],
            reward_scaling=p["reward_scaling"],
            clipping_epsilon=p["clipping_epsilon"],
            vf_loss_coefficient=p["vf_loss_coefficient"],
            max_grad_norm=p["max_grad_norm"],
        )
    wall = time.perf_counter() - t0
    if len(epochs) != repeats + 1:
        raise RuntimeError(f"Brax ran {len(epochs)} epochs, expected {repeats + 1}")
    sps = [e[0] for e in epochs[1:]]
    first_epoch_s = epochs[0][1]
    steady_epoch_s = s.steps_per_call / median(sps)
    return summary(
        sps,
        steps_per_cpu_s=median([s.steps_per_call / c for c in cpu["epochs"]]),
        cpu_s_repeats=cpu["epochs"],
        compile_s=record.get("compile_s"),
        compile_s_from_first_epoch=first_epoch_s - steady_epoch_s,
        memory=record.get("memory"),
        wall_s_including_interleaved_runs=wall,
        distribution="normal (unsquashed), state-independent std (noise_std_type='log')",
    )
