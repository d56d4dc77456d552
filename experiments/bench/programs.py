"""Our compiled programs: fused training, rollout alone, update alone.

Each is compiled ahead of time and timed call by call (:class:`timing.Program`); one call is
``train_steps`` of its work in a ``lax.scan``, the structure of one Brax "epoch".
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from cimppo_jax.brax.trainer import init_train_state, make_rollout, make_train_step
from cimppo_jax.ppo.agent import make_network
from cimppo_jax.ppo.update import make_update
from experiments.bench import configs
from experiments.bench.flops import matmul_flops
from experiments.bench.memory import memory_stats
from experiments.bench.settings import Setting
from experiments.bench.timing import Program, compile_ahead

_INIT_CACHE: dict = {}


def cached(cache: dict, key, make):
    """``cache[key]``, made by ``make()`` the first time: sections share compiled programs."""
    if key not in cache:
        cache[key] = make()
    return cache[key]


def initial_state(s: Setting, seed: int = 0):
    """A fresh copy of the initial :class:`TrainState` of ``s`` (any penalty, any length).

    The state's structure and values do not depend on the penalty or on ``train_steps``,
    so the (slow, for ant) jitted env reset and init run once per setting; every program
    gets its own copy because it donates its state.
    """
    key = (dataclasses.replace(s, train_steps=1), seed)
    if key not in _INIT_CACHE:
        init = jax.jit(functools.partial(init_train_state, configs.train_config(key[0])))
        _INIT_CACHE[key] = jax.block_until_ready(init(jax.random.PRNGKey(seed)))
    return jax.tree.map(jnp.copy, _INIT_CACHE[key])


class FusedTrain(Program):
    """Our fused trainer: ``train_steps`` jitted training steps in one call (a scan).

    The same structure as one Brax epoch: a ``lax.scan`` over training steps whose metrics
    are averaged; the state is donated.
    """

    def __init__(self, s: Setting, penalty: str = "clip", seed: int = 0):
        super().__init__()
        self.config = configs.train_config(s, penalty)
        self.hparams = jax.tree.map(jnp.asarray, self.config.hparams)
        step = make_train_step(self.config)

        def chunk(state, hparams):
            state, metrics = jax.lax.scan(
                lambda st, _: step(st, hparams), state, None, length=s.train_steps
            )
            return state, jax.tree.map(jnp.mean, metrics)

        self.state = initial_state(s, seed)
        self.compiled, self.compile_s = compile_ahead(chunk, self.state, self.hparams, donate=(0,))
        self.memory = memory_stats(self.compiled)
        self.steps_per_call = s.steps_per_call

    def _call(self):
        self.state, metrics = self.compiled(self.state, self.hparams)
        return self.state, metrics


class RolloutOnly(Program):
    """``train_steps`` rollouts (env step + policy forward, no learning) in one call.

    The last rollout's batch is kept (``self.batch``): the training step hands the same
    batch to the update, and :class:`UpdateOnly` learns from it.
    """

    def __init__(self, s: Setting, seed: int = 0):
        super().__init__()
        rollout = make_rollout(configs.train_config(s))

        def chunk(state):
            def body(st, _):
                st, batch, _ = rollout(st)
                return st, jnp.sum(batch.reward)

            state, _ = jax.lax.scan(body, state, None, length=s.train_steps - 1)
            state, batch, _ = rollout(state)
            return state, batch

        self.state = initial_state(s, seed)
        self.compiled, self.compile_s = compile_ahead(chunk, self.state, donate=(0,))
        self.memory = memory_stats(self.compiled)
        self.steps_per_call = s.steps_per_call
        self.batch = None

    def _call(self):
        self.state, self.batch = self.compiled(self.state)
        return self.state, self.batch


class UpdateOnly(Program):
    """``train_steps`` PPO updates (GAE + epochs x minibatches) of one fixed rollout batch.

    Reports env steps/s as if each update had its rollout for free, so its rate compares
    with the others; ``matmul_flops`` is one update's count (see :func:`flops.matmul_flops`).
    """

    def __init__(self, s: Setting, batch, penalty: str = "clip", seed: int = 0):
        super().__init__()
        config = configs.train_config(s, penalty)
        self.hparams = jax.tree.map(jnp.asarray, config.hparams)
        env = configs.brax_env(config)
        update = make_update(make_network(config.ppo, env.action_size), config.ppo)
        self.batch = batch
        self.learner = initial_state(s, seed).learner

        def chunk(learner, batch, hparams):
            learner, metrics = jax.lax.scan(
                lambda ln, _: update(ln, batch, hparams), learner, None, length=s.train_steps
            )
            return learner, jax.tree.map(jnp.mean, metrics)

        self.matmul_flops, self.while_loops = matmul_flops(
            update, self.learner, self.batch, self.hparams
        )
        self.compiled, self.compile_s = compile_ahead(
            chunk, self.learner, self.batch, self.hparams, donate=(0,)
        )
        self.memory = memory_stats(self.compiled)
        self.train_steps = s.train_steps
        self.steps_per_call = s.steps_per_call

    def _call(self):
        self.learner, metrics = self.compiled(self.learner, self.batch, self.hparams)
        return self.learner, metrics

    def seconds_per_update(self, repeats: int) -> list[float]:
        return [t / self.train_steps for t in self.wall_s[-repeats:]]
