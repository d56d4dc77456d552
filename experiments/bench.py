"""Throughput benchmark: the fused trainer against Brax's PPO, its limits, its scaling.

Usage::

    python -m experiments.bench --quick --out runs/bench_quick     # 2-core CPU, < 10 min
    python -m experiments.bench --full --out runs/bench_full       # a GPU
    python -m experiments.bench --quick --sections fused,limits    # some sections only

Writes ``DIR/bench.json`` (after every section, so a partial run keeps what it measured)
and the generated tables of ``docs/BENCHMARKS.md`` (between its markers; ``--no-doc``
skips it). Sections:

``fused``
    Our fused trainer (:func:`cimppo_jax.ppo.brax_trainer.make_train_step`) against Brax's
    ``brax.training.agents.ppo.train`` at identical settings, with the clip penalty; then
    our kl and cim penalties against our clip.
``limits``
    Rollout alone (env step + policy forward) and the update alone, at the same sizes: how
    close training gets to the rollout rate, the split of a training step, and the update's
    matmul FLOP/s against this machine's measured ``jnp.dot`` rate.
``scaling``
    Steps/s and memory as ``num_envs`` grows; 1, 4, 16 seeds vmapped in one program
    against the same seeds one after another.
``host``
    The Gymnasium host adapter (:mod:`cimppo_jax.gym`) against its raw vector env.

Method (see docs/BENCHMARKS.md): each figure is the median of ``repeats`` timed calls
after one untimed warm-up call; compared programs run interleaved (A, B, A, B, ...) and a
ratio is the median of the pair-by-pair ratios. Compile time is ``lower + compile`` of the
timed program, peak memory is XLA's buffer assignment of it (``memory_analysis``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import importlib
import json
import os
import sys
import time
import types
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cimppo_jax.config import PenaltyConfig
from cimppo_jax.networks import ACTIVATIONS, NetworkConfig
from cimppo_jax.ppo.agent import make_network
from cimppo_jax.ppo.brax_trainer import (
    TrainConfig,
    init_train_state,
    make_env,
    make_rollout,
    make_train_step,
    train,
)
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.update import make_update
from experiments import bench_utils as bu

SECTIONS = ("fused", "limits", "scaling", "host")
PENALTIES = ("clip", "kl", "cim")
DEFAULT_DOC = Path(__file__).resolve().parents[1] / "docs" / "BENCHMARKS.md"


# ----------------------------------------------------------------------------- settings


@dataclasses.dataclass(frozen=True)
class Net:
    """Hidden widths and activation of the policy and the value network."""

    actor: tuple
    critic: tuple
    activation: str


NETS = {
    "ours": Net((64, 64), (64, 64), "tanh"),  # PPOConfig's defaults
    "brax": Net((32,) * 4, (256,) * 5, "swish"),  # ppo_networks.make_ppo_networks' defaults
}

# Brax's published inverted_pendulum / ant PPO settings (brax README and training notebook):
# num_envs=2048 (ant 4096), batch_size=1024 (ant 2048), num_minibatches=32, unroll_length=5,
# num_updates_per_batch=4, discounting=0.97, learning_rate=3e-4, entropy_cost=1e-2,
# reward_scaling=10, normalize_observations=True, episode_length=1000. The clip range and
# the gradient-norm clip are not published for these tasks; both trainers use 0.2 and 0.5.
PUBLISHED = {
    "discounting": 0.97,
    "gae_lambda": 0.95,
    "learning_rate": 3e-4,
    "entropy_cost": 1e-2,
    "reward_scaling": 10.0,
    "clipping_epsilon": 0.2,
    "vf_loss_coefficient": 0.5,
    "max_grad_norm": 0.5,
}


@dataclasses.dataclass(frozen=True)
class Setting:
    """One training configuration, identical for both trainers.

    ``train_steps`` training steps (each one rollout of ``num_envs x unroll_length`` and one
    update) make one timed call, as one Brax "epoch" between two evaluations.
    """

    env: str
    num_envs: int
    unroll_length: int
    train_steps: int
    net: str = "ours"
    num_minibatches: int = 32
    num_epochs: int = 4
    backend: str = "generalized"
    episode_length: int = 1000

    @property
    def batch(self) -> int:
        return self.num_envs * self.unroll_length

    @property
    def steps_per_call(self) -> int:
        return self.batch * self.train_steps

    @property
    def label(self) -> str:
        return f"{self.env}/{self.net}/{self.num_envs}x{self.unroll_length}"

    def describe(self) -> dict:
        net = NETS[self.net]
        return {
            **dataclasses.asdict(self),
            "network": {
                "policy_hidden": list(net.actor),
                "value_hidden": list(net.critic),
                "activation": net.activation,
            },
            "env_steps_per_training_step": self.batch,
            "minibatch_size": self.batch // self.num_minibatches,
            "brax_batch_size": self.num_envs // self.num_minibatches,
            "normalize_observations": True,
            **PUBLISHED,
        }


@dataclasses.dataclass(frozen=True)
class Sizes:
    """Everything a run measures."""

    name: str
    repeats: int
    fused: tuple  # Settings compared with Brax (and kl / cim against clip)
    limits: tuple  # Settings whose rollout and update are measured alone
    limit_targets: tuple  # labels of the Settings the 0.5x rollout-limit target applies to
    scaling_env: str
    scaling_unroll: int
    scaling_num_envs: tuple
    scaling_steps: int  # env steps per timed call (sets train_steps per num_envs)
    seeds: tuple
    seed_num_envs: int
    seed_updates: int
    matmul_sizes: tuple
    host_envs: tuple
    host_repeats: int
    host_unroll: dict  # env -> shorter unroll than the preset's (quick sizes), or absent
    scaling_minibatches: int = 32
    scaling_epochs: int = 4
    penalties: tuple = PENALTIES  # ours, each against clip (clip is always run)
    penalty_envs: tuple | None = None  # envs whose fused Settings run them (None: all)


def quick_sizes() -> Sizes:
    # Short calls, many pairs: on a shared machine more pairs make a steadier median.
    ip = Setting("inverted_pendulum", 2048, 5, 2)  # Brax's published sizes
    ant = Setting("ant", 512, 5, 1)  # ant compiles slowly and steps ~20x slower on a CPU
    return Sizes(
        name="quick",
        repeats=7,
        fused=(ip, ant),
        # kl / cim cost the same update time on any env; ant's physics would only dilute it
        penalty_envs=("inverted_pendulum",),
        limits=(ip, Setting("inverted_pendulum", 2048, 5, 1, net="brax"), ant),
        limit_targets=(ip.label,),
        scaling_env="inverted_pendulum",
        scaling_unroll=5,
        scaling_num_envs=(256, 1024, 2048, 8192),  # 2048 x 5 x 2 = the fused program
        scaling_steps=20_480,
        seeds=(1, 4, 16),
        seed_num_envs=256,
        seed_updates=8,
        matmul_sizes=(1024, 2048),
        host_envs=("BipedalWalker-v3", "Pendulum-v1"),
        host_repeats=3,
        host_unroll={"BipedalWalker-v3": 256},  # 32 envs x 256, minibatches of 64 as tuned
    )


def full_sizes() -> Sizes:
    ip = Setting("inverted_pendulum", 2048, 5, 20)
    ip_b = Setting("inverted_pendulum", 2048, 5, 10, net="brax")
    ant = Setting("ant", 4096, 5, 10)
    ant_b = Setting("ant", 4096, 5, 5, net="brax")
    gpu = jax.default_backend() != "cpu"
    return Sizes(
        name="full",
        repeats=10,
        fused=(ip, ant, ip_b, ant_b),
        limits=(ip, ip_b, ant, ant_b),
        limit_targets=(ip.label,),
        scaling_env="inverted_pendulum",
        scaling_unroll=5,
        scaling_num_envs=(256, 512, 1024, 2048, 4096, 8192) + ((16384, 32768) if gpu else ()),
        scaling_steps=327_680,
        seeds=(1, 4, 16),
        seed_num_envs=2048 if gpu else 512,
        seed_updates=20,
        matmul_sizes=(2048, 4096, 8192) if gpu else (1024, 2048, 4096),
        host_envs=("BipedalWalker-v3", "Pendulum-v1"),
        host_repeats=5,
        host_unroll={},
    )


def hyperparams(penalty: str) -> Hyperparams:
    p = PUBLISHED
    return Hyperparams(
        actor_lr=p["learning_rate"],
        critic_lr=p["learning_rate"],
        gamma=p["discounting"],
        gae_lambda=p["gae_lambda"],
        vf_coef=p["vf_loss_coefficient"],
        ent_coef=p["entropy_cost"],
        reward_scale=p["reward_scaling"],
        penalty=PenaltyConfig(penalty=penalty, epsilon=p["clipping_epsilon"]),
    )


def ppo_config(s: Setting) -> PPOConfig:
    net = NETS[s.net]
    return PPOConfig(
        num_epochs=s.num_epochs,
        num_minibatches=s.num_minibatches,
        network=NetworkConfig(
            actor_widths=net.actor, critic_widths=net.critic, activation=net.activation
        ),
        normalize_obs=True,
        max_grad_norm=PUBLISHED["max_grad_norm"],
    )


def train_config(s: Setting, penalty: str = "clip", total_steps: int | None = None):
    return TrainConfig(
        env=s.env,
        backend=s.backend,
        max_episode_steps=s.episode_length,
        num_envs=s.num_envs,
        unroll_length=s.unroll_length,
        total_steps=total_steps or s.steps_per_call,
        ppo=ppo_config(s),
        hparams=hyperparams(penalty),
    )


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------- our programs


_INIT_CACHE: dict = {}


def initial_state(s: Setting, seed: int = 0):
    """A fresh copy of the initial :class:`TrainState` of ``s`` (any penalty, any length).

    The state's structure and values do not depend on the penalty or on ``train_steps``,
    so the (slow, for ant) jitted env reset and init run once per setting; every program
    gets its own copy because it donates its state.
    """
    key = (dataclasses.replace(s, train_steps=1), seed)
    if key not in _INIT_CACHE:
        config = train_config(key[0])
        init = jax.jit(functools.partial(init_train_state, config))
        _INIT_CACHE[key] = jax.block_until_ready(init(jax.random.PRNGKey(seed)))
    return jax.tree.map(jnp.copy, _INIT_CACHE[key])


def _compile(fn, *args, donate=()):
    t0 = time.perf_counter()
    compiled = jax.jit(fn, donate_argnums=donate).lower(*args).compile()
    return compiled, time.perf_counter() - t0


class Program:
    """A compiled program timed call by call.

    ``run()`` makes one call, waits for its outputs, and returns env steps per second of
    wall-clock time. It also records the call's process CPU time (all threads): on a shared
    machine, steps per CPU-second is the steadier figure (see docs/BENCHMARKS.md).
    """

    steps_per_call: int
    compile_s: float
    memory: dict | None

    def __init__(self):
        self.wall_s: list[float] = []
        self.cpu_s: list[float] = []

    def _call(self):
        raise NotImplementedError

    def run(self) -> float:
        c0, t0 = time.process_time(), time.perf_counter()
        jax.block_until_ready(self._call())
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        self.wall_s.append(wall)
        self.cpu_s.append(cpu)
        return self.steps_per_call / wall

    def info(self, repeats: int) -> dict:
        cpu = self.cpu_s[-repeats:]
        return {
            "steps_per_cpu_s": bu.median([self.steps_per_call / c for c in cpu]),
            "cpu_s_repeats": cpu,
            "compile_s": self.compile_s,
            "memory": self.memory,
        }


class FusedTrain(Program):
    """Our fused trainer: ``train_steps`` jitted training steps in one call (a scan).

    The same structure as one Brax epoch: a ``lax.scan`` over training steps whose metrics
    are averaged; the state is donated.
    """

    def __init__(self, s: Setting, penalty: str = "clip", seed: int = 0):
        super().__init__()
        self.config = train_config(s, penalty)
        self.hparams = jax.tree.map(jnp.asarray, self.config.hparams)
        step = make_train_step(self.config)

        def chunk(state, hparams):
            state, metrics = jax.lax.scan(
                lambda st, _: step(st, hparams), state, None, length=s.train_steps
            )
            return state, jax.tree.map(jnp.mean, metrics)

        self.state = initial_state(s, seed)
        self.compiled, self.compile_s = _compile(chunk, self.state, self.hparams, donate=(0,))
        self.memory = bu.memory_stats(self.compiled)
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
        rollout = make_rollout(train_config(s))

        def chunk(state):
            def body(st, _):
                st, batch, _ = rollout(st)
                return st, jnp.sum(batch.reward)

            state, _ = jax.lax.scan(body, state, None, length=s.train_steps - 1)
            state, batch, _ = rollout(state)
            return state, batch

        self.state = initial_state(s, seed)
        self.compiled, self.compile_s = _compile(chunk, self.state, donate=(0,))
        self.memory = bu.memory_stats(self.compiled)
        self.steps_per_call = s.steps_per_call
        self.batch = None

    def _call(self):
        self.state, self.batch = self.compiled(self.state)
        return self.state, self.batch


class UpdateOnly(Program):
    """``train_steps`` PPO updates (GAE + epochs x minibatches) of one fixed rollout batch.

    Reports env steps/s as if each update had its rollout for free, so its rate compares
    with the others; ``matmul_flops`` is one update's count (see :func:`bu.matmul_flops`).
    """

    def __init__(self, s: Setting, batch, penalty: str = "clip", seed: int = 0):
        super().__init__()
        config = train_config(s, penalty)
        self.hparams = jax.tree.map(jnp.asarray, config.hparams)
        env = make_env(config.env, config.backend, config.episode_length, config.action_repeat)
        update = make_update(make_network(config.ppo, env.action_size), config.ppo)
        self.batch = batch
        self.learner = initial_state(s, seed).learner

        def chunk(learner, batch, hparams):
            learner, metrics = jax.lax.scan(
                lambda ln, _: update(ln, batch, hparams), learner, None, length=s.train_steps
            )
            return learner, jax.tree.map(jnp.mean, metrics)

        self.matmul_flops, self.while_loops = bu.matmul_flops(
            update, self.learner, self.batch, self.hparams
        )
        self.compiled, self.compile_s = _compile(
            chunk, self.learner, self.batch, self.hparams, donate=(0,)
        )
        self.memory = bu.memory_stats(self.compiled)
        self.train_steps = s.train_steps
        self.steps_per_call = s.steps_per_call

    def _call(self):
        self.learner, metrics = self.compiled(self.learner, self.batch, self.hparams)
        return self.learner, metrics

    def seconds_per_update(self, repeats: int) -> list[float]:
        return [t / self.train_steps for t in self.wall_s[-repeats:]]


def with_cpu(fn: Callable[[], float], store: list) -> Callable[[], float]:
    """``fn`` that also appends the process CPU time of each call to ``store``."""

    def call():
        c0 = time.process_time()
        out = fn()
        store.append(time.process_time() - c0)
        return out

    return call


def interleaved(programs: dict[str, Callable[[], float]], repeats: int) -> dict[str, list]:
    """One untimed warm-up call each, then ``repeats`` rounds, the order rotating per round."""
    names = list(programs)
    for name in names:
        programs[name]()
    out = {name: [] for name in names}
    for r in range(repeats):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            out[name].append(programs[name]())
    return out


def summary(sps: Sequence[float], program: Program | None = None, **extra) -> dict:
    out = {"steps_per_s": bu.median(sps), "steps_per_s_repeats": list(sps)}
    if program is not None:
        out.update(program.info(len(sps)))
    out.update(extra)
    return out


# ---------------------------------------------------------------------- Brax's trainer


class _JaxProxy(types.ModuleType):
    """``jax`` as Brax's train module sees it, with ``pmap`` swapped (see :func:`brax_ppo`)."""

    def __init__(self, pmap):
        super().__init__("jax")
        self.pmap = pmap

    def __getattr__(self, name):
        return getattr(jax, name)


@contextlib.contextmanager
def _record_epoch_compile(module, record: dict):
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
                record["memory"] = bu.memory_stats(cache["compiled"])
            return cache["compiled"](*call_args)

        return call

    real = module.jax
    module.jax = _JaxProxy(pmap)
    try:
        yield
    finally:
        module.jax = real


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
    from brax import envs
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo_train

    net = NETS[s.net]
    factory = functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=net.actor,
        value_hidden_layer_sizes=net.critic,
        activation=ACTIVATIONS[net.activation],
        # An unsquashed Gaussian with a state-independent std, as ours (Brax's default is
        # tanh-squashed with a state-dependent std).
        distribution_type="normal",
        noise_std_type="log",
        init_noise_std=1.0,
    )
    env = envs.get_environment(s.env, backend=s.backend)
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
    with _record_epoch_compile(ppo_train, record), warnings.catch_warnings():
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
    steady_epoch_s = s.steps_per_call / bu.median(sps)
    return summary(
        sps,
        steps_per_cpu_s=bu.median([s.steps_per_call / c for c in cpu["epochs"]]),
        cpu_s_repeats=cpu["epochs"],
        compile_s=record.get("compile_s"),
        compile_s_from_first_epoch=first_epoch_s - steady_epoch_s,
        memory=record.get("memory"),
        wall_s_including_interleaved_runs=wall,
        distribution="normal (unsquashed), state-independent std (noise_std_type='log')",
    )


# ------------------------------------------------------------------------------ sections


def section_fused(sizes: Sizes, cache: dict) -> dict:
    """Ours (clip, kl, cim) against Brax (clip), all interleaved in one Brax run per env."""
    out = {}
    for s in sizes.fused:
        penalties = ("clip",)
        if sizes.penalty_envs is None or s.env in sizes.penalty_envs:
            penalties += tuple(p for p in sizes.penalties if p != "clip")
        log(f"fused {s.label}: compiling ours ({', '.join(penalties)})")
        ours = {}
        for pen in penalties:
            ours[pen] = cache_get(cache, ("train", s, pen), lambda s=s, pen=pen: FusedTrain(s, pen))
            log(f"  ours {pen}: compile {ours[pen].compile_s:.1f} s")
        runs = {pen: [] for pen in penalties}
        for pen in penalties:
            ours[pen].run()  # warm-up

        def between(i, ours=ours, runs=runs, penalties=penalties):
            k = i % len(penalties)
            for pen in penalties[k:] + penalties[:k]:
                runs[pen].append(ours[pen].run())

        log(f"fused {s.label}: Brax's trainer, {sizes.repeats} timed epochs, ours interleaved")
        brax = brax_ppo(s, sizes.repeats, between)
        log(
            f"  brax compile {_s(brax['compile_s'])} s, {brax['steps_per_s']:.0f} steps/s; "
            f"ours {bu.median(runs['clip']):.0f} steps/s"
        )
        cpu_sps = {p: [s.steps_per_call / c for c in ours[p].cpu_s[-sizes.repeats :]]
                   for p in penalties}  # fmt: skip
        brax_cpu_sps = [s.steps_per_call / c for c in brax["cpu_s_repeats"]]
        comparisons = {
            "ours_vs_brax": bu.compare(
                runs["clip"],
                brax["steps_per_s_repeats"],
                b_name="brax",
                ratio_key="ratio_vs_brax",
                target=1.25,
                cpu=(cpu_sps["clip"], brax_cpu_sps),
            ),  # fmt: skip
        }
        for pen in penalties[1:]:
            comparisons[f"{pen}_vs_clip"] = bu.penalty_cost(
                runs[pen], runs["clip"], cpu=(cpu_sps[pen], cpu_sps["clip"])
            )
        out[s.label] = {
            "setting": s.describe(),
            "runs": {
                "brax_clip": brax,
                **{f"ours_{pen}": summary(runs[pen], ours[pen]) for pen in penalties},
            },
            "comparisons": comparisons,
        }
    return out


def cache_get(cache: dict, key, make):
    if key not in cache:
        cache[key] = make()
    return cache[key]


class Matmul(Program):
    """One float32 ``jnp.dot`` of two ``n x n`` matrices; its "steps" are its FLOPs."""

    def __init__(self, n: int):
        super().__init__()
        key_a, key_b = jax.random.split(jax.random.PRNGKey(n))
        self.a = jax.random.normal(key_a, (n, n), jnp.float32)
        self.b = jax.random.normal(key_b, (n, n), jnp.float32)
        self.compiled, self.compile_s = _compile(jnp.dot, self.a, self.b)
        self.memory = None
        self.steps_per_call = 2 * n**3

    def _call(self):
        return self.compiled(self.a, self.b)


def section_limits(sizes: Sizes, cache: dict, peak: dict) -> dict:
    """Training against rollout alone and update alone, at the same sizes, interleaved.

    The machine's matmul rate (``peak``'s best size) is measured in the same rounds, so
    the update's efficiency is a pair-by-pair ratio too.
    """
    out = {}
    for s in sizes.limits:
        log(f"limits {s.label}: compiling train, rollout-only, update-only")
        rollout = RolloutOnly(s)
        rollout.run()  # a real batch for the update
        progs = {
            "train": cache_get(cache, ("train", s, "clip"), lambda s=s: FusedTrain(s, "clip")),
            "rollout_only": rollout,
            "update_only": UpdateOnly(s, rollout.batch),
            "matmul": cache_get(
                cache, ("matmul", peak["best_size"]), lambda: Matmul(peak["best_size"])
            ),  # fmt: skip
        }
        sps = interleaved({k: p.run for k, p in progs.items()}, sizes.repeats)
        upd, mm, r = progs["update_only"], sps.pop("matmul"), sizes.repeats
        cpu = {k: progs[k].cpu_s[-r:] for k in sps}
        wall = {k: progs[k].wall_s[-r:] for k in sps}
        per_step = {k: [t / s.train_steps for t in v] for k, v in wall.items()}
        cpu_per_step = {k: [t / s.train_steps for t in v] for k, v in cpu.items()}
        flops_per_s = [upd.matmul_flops / t for t in per_step["update_only"]]
        efficiency = bu.pair_ratios(flops_per_s, mm)
        mm_cpu = [progs["matmul"].steps_per_call / c for c in progs["matmul"].cpu_s[-r:]]
        cpu_efficiency = bu.pair_ratios(
            [upd.matmul_flops / t for t in cpu_per_step["update_only"]], mm_cpu
        )
        target = 0.5 if s.label in sizes.limit_targets else None
        ratio = bu.compare(
            sps["train"], sps["rollout_only"], b_name="rollout_only",
            ratio_key="ratio_vs_limit", target=target,
            target_text="ratio_vs_limit >= 0.5" if target else None,
            cpu=([s.steps_per_call / c for c in cpu["train"]],
                 [s.steps_per_call / c for c in cpu["rollout_only"]]),
        )  # fmt: skip

        def share(times):
            ro, up = times["rollout_only"], times["update_only"]
            return bu.median([u / (a + u) for a, u in zip(ro, up, strict=True)])

        out[s.label] = {
            "setting": s.describe(),
            "runs": {k: summary(sps[k], progs[k]) for k in sps},
            "train_vs_rollout_limit": ratio,
            "time_split_per_training_step": {
                "train_s": bu.median(per_step["train"]),
                "rollout_s": bu.median(per_step["rollout_only"]),
                "update_s": bu.median(per_step["update_only"]),
                "update_share": share(per_step),
                "rollout_share": 1.0 - share(per_step),
                "update_share_cpu": share(cpu_per_step),
                "unaccounted_s": bu.median(
                    [t - a - u for t, a, u in zip(*per_step.values(), strict=True)]
                ),
                "method": "rollout and update timed alone at the same sizes, interleaved "
                "with training; share = update / (rollout + update), pair by pair; "
                "update_share_cpu from process CPU time",
            },
            "update_flops": {
                "matmul_flops_per_update": upd.matmul_flops,
                "count": "dot_general FLOPs of the update's jaxpr, scans multiplied out"
                + (f" ({upd.while_loops} while loops counted once)" if upd.while_loops else ""),
                "flops_per_s": bu.median(flops_per_s),
                "matmul_peak_flops_per_s": bu.median(mm),
                "matmul_size": peak["best_size"],
                "efficiency_vs_peak": bu.median(efficiency),
                "efficiency_vs_peak_cpu": bu.median(cpu_efficiency),
                "method": "update FLOP/s over the jnp.dot rate measured in the same rounds, "
                "pair by pair; _cpu: the same with process CPU time",
            },
        }
        log(
            f"  train {ratio['steps_per_s']:.0f}, rollout-only "
            f"{ratio['rollout_only_steps_per_s']:.0f} steps/s (x{ratio['ratio_vs_limit']:.2f}); "
            f"update share {share(per_step):.0%}, {bu.fmt_flops(bu.median(flops_per_s))} "
            f"({bu.median(efficiency):.0%} of jnp.dot)"
        )
    return out


class SeedRuns:
    """Whole runs ``train(config, key)``: one seed per call, or ``num_seeds`` vmapped in one."""

    def __init__(self, config: TrainConfig):
        self.run = functools.partial(train, config)
        self.steps_per_seed = config.num_updates * config.steps_per_update
        key = jax.random.PRNGKey(0)
        self.single, self.single_compile_s = _compile(self.run, key)
        self.single_memory = bu.memory_stats(self.single)

    def vmapped(self, num_seeds: int):
        """``(compiled, compile_s, memory, keys)`` of the ``num_seeds``-seed program."""
        keys = jax.random.split(jax.random.PRNGKey(0), num_seeds)
        compiled, compile_s = _compile(jax.vmap(self.run), keys)
        return compiled, compile_s, bu.memory_stats(compiled), keys

    def sequential(self, keys) -> float:
        """Seconds to run the one-seed program once per key, one after another."""
        t0 = time.perf_counter()
        for key in keys:
            jax.block_until_ready(self.single(key))
        return time.perf_counter() - t0


def section_scaling(sizes: Sizes, cache: dict) -> dict:
    """Steps/s and memory against num_envs; vmapped seeds against sequential seeds."""
    log(f"scaling num_envs {sizes.scaling_num_envs}")
    progs = {}
    for n in sizes.scaling_num_envs:
        k = max(1, round(sizes.scaling_steps / (n * sizes.scaling_unroll)))
        s = Setting(
            sizes.scaling_env, n, sizes.scaling_unroll, k,
            num_minibatches=sizes.scaling_minibatches, num_epochs=sizes.scaling_epochs,
        )  # fmt: skip
        progs[n] = (s, cache_get(cache, ("train", s, "clip"), lambda s=s: FusedTrain(s, "clip")))
        log(f"  num_envs={n}: compile {progs[n][1].compile_s:.1f} s")
    sps = interleaved({n: p.run for n, (_, p) in progs.items()}, sizes.repeats)
    base = sizes.scaling_num_envs[0]
    num_envs = []
    for n, (s, p) in progs.items():
        row = {"num_envs": n, "train_steps_per_call": s.train_steps, **summary(sps[n], p)}
        row["ratio_vs_smallest"] = bu.median(bu.pair_ratios(sps[n], sps[base]))
        num_envs.append(row)
        log(f"  num_envs={n}: {row['steps_per_s']:.0f} steps/s")

    seed_setting = Setting(
        sizes.scaling_env, sizes.seed_num_envs, sizes.scaling_unroll, 1,
        num_minibatches=sizes.scaling_minibatches, num_epochs=sizes.scaling_epochs,
    )  # fmt: skip
    config = train_config(seed_setting, total_steps=sizes.seed_updates * seed_setting.batch)
    log(f"scaling seeds {sizes.seeds} x {sizes.seed_num_envs} envs, {config.num_updates} updates")
    runs = SeedRuns(config)
    seeds = []
    for num in sizes.seeds:
        row = {
            "num_seeds": num,
            "num_envs_per_seed": sizes.seed_num_envs,
            "updates_per_seed": config.num_updates,
        }
        keys = jax.random.split(jax.random.PRNGKey(0), num)
        steps = num * runs.steps_per_seed
        if num == 1:  # one seed: the one-seed program is the whole story
            t = interleaved({"sequential": lambda k=keys: runs.sequential(k)}, sizes.repeats)
            row["sequential"] = {
                "seconds": bu.median(t["sequential"]),
                "seconds_repeats": t["sequential"],
                "steps_per_s": steps / bu.median(t["sequential"]),
                "compile_s": runs.single_compile_s,
                "memory": runs.single_memory,
            }
            seeds.append(row)
            log(f"  1 seed: {row['sequential']['seconds']:.2f} s")
            continue
        compiled, compile_s, memory, keys = runs.vmapped(num)
        cpu = {"vmapped": [], "sequential": []}
        t = interleaved(
            {
                "vmapped": with_cpu(lambda c=compiled, k=keys: bu.timed(c, k)[1], cpu["vmapped"]),
                "sequential": with_cpu(lambda k=keys: runs.sequential(k), cpu["sequential"]),
            },
            sizes.repeats,
        )
        speedup = bu.pair_ratios(t["sequential"], t["vmapped"])
        cpu_speedup = bu.pair_ratios(
            cpu["sequential"][-sizes.repeats :], cpu["vmapped"][-sizes.repeats :]
        )
        total_v = compile_s + bu.median(t["vmapped"])
        total_s = runs.single_compile_s + bu.median(t["sequential"])
        row.update(
            vmapped={
                "seconds": bu.median(t["vmapped"]),
                "seconds_repeats": t["vmapped"],
                "steps_per_s": steps / bu.median(t["vmapped"]),
                "compile_s": compile_s,
                "memory": memory,
            },
            sequential={
                "seconds": bu.median(t["sequential"]),
                "seconds_repeats": t["sequential"],
                "steps_per_s": steps / bu.median(t["sequential"]),
                "compile_s": runs.single_compile_s,
                "memory": runs.single_memory,
            },
            # the steps/s ratio: sequential time / vmapped time, pair by pair
            ratio_vs_sequential=bu.median(speedup),
            pair_ratios=speedup,
            cpu_ratio=bu.median(cpu_speedup),
            including_compile={
                "vmapped_s": total_v,
                "sequential_s": total_s,
                "ratio_vs_sequential": total_s / total_v,
            },
        )
        if num == max(sizes.seeds):
            row["target"] = f"{num} vmapped seeds take less time than {num} sequential runs"
            row["met"] = bool(row["ratio_vs_sequential"] > 1.0)
            row["met_cpu_time"] = bool(row["cpu_ratio"] > 1.0)
        seeds.append(row)
        log(
            f"  {num} seeds: vmapped {row['vmapped']['seconds']:.2f} s, sequential "
            f"{row['sequential']['seconds']:.2f} s (x{row['ratio_vs_sequential']:.2f})"
        )
    return {"env": sizes.scaling_env, "num_envs": num_envs, "seeds": seeds}


# ------------------------------------------------------------------------------ host section


HOST_NEEDS = (
    "cimppo_jax.gym.presets.make_config",
    "cimppo_jax.gym.trainer.GymTrainer",
    "cimppo_jax.gym.envs.make_vector_env",
)
HOST_PENALTY = "cim"  # the presets' default; the penalty barely matters to the host loop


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


def host_config(name: str, unroll_length: int | None = None):
    """The ``tuned`` preset of ``name``, optionally with a shorter unroll.

    A shorter unroll keeps the preset's minibatch size and epochs (the number of
    minibatches shrinks with the batch), so the update work per env step is unchanged.
    """
    from cimppo_jax.gym.presets import make_config

    config = make_config("tuned", name, penalty=HOST_PENALTY)
    if unroll_length is None or unroll_length >= config.unroll_length:
        return config
    minibatch = config.num_envs * config.unroll_length // config.ppo.num_minibatches
    num_minibatches = max(1, config.num_envs * unroll_length // minibatch)
    return dataclasses.replace(
        config,
        unroll_length=unroll_length,
        total_steps=config.num_envs * unroll_length,
        ppo=dataclasses.replace(config.ppo, num_minibatches=num_minibatches),
    )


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

    n, t = config.num_envs, config.unroll_length
    raw_envs = make_vector_env(config.env, n, config.vector, config.max_episode_steps)
    trainer = GymTrainer(config, seeds=[0])
    try:
        raw_envs.reset(seed=12345)
        space = raw_envs.action_space
        rng = np.random.default_rng(0)

        def raw() -> float:
            t0 = time.perf_counter()
            for _ in range(t):
                raw_envs.step(rng.uniform(space.low, space.high).astype(space.dtype))
            return n * t / (time.perf_counter() - t0)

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
            return n * t / (t2 - t0)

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
    env_s, rest_s, update_s = (bu.median([x[i] for x in split]) for i in range(3))
    total = env_s + rest_s + update_s
    p = config.ppo
    return {
        "config": {
            "preset": "tuned",
            "penalty": HOST_PENALTY,
            "num_envs": n,
            "unroll_length": t,
            "vector": config.vector,
            "num_epochs": p.num_epochs,
            "num_minibatches": p.num_minibatches,
            "minibatch_size": n * t // p.num_minibatches,
        },
        "runs": {
            "train": {
                "steps_per_s": bu.median(sps["train"]),
                "steps_per_s_repeats": sps["train"],
                **compile_s,
            },
            "raw_env": {
                "steps_per_s": bu.median(sps["raw_env"]),
                "steps_per_s_repeats": sps["raw_env"],
            },
        },  # fmt: skip
        "train_vs_raw_env": bu.compare(
            sps["train"],
            sps["raw_env"],
            b_name="raw_env",
            ratio_key="ratio_vs_limit",
            target=0.7,
            target_text="ratio_vs_limit >= 0.7",
            cpu=tuple([n * t / c for c in cpu[k][-repeats:]] for k in ("train", "raw_env")),
        ),  # fmt: skip  # fmt: skip
        "time_split_per_update": {
            "env_stepping_s": env_s,
            "policy_and_host_s": rest_s,
            "update_s": update_s,
            "env_share": env_s / total,
            "policy_and_host_share": rest_s / total,
            "update_share": update_s / total,
            "method": "medians over the timed rounds: the env's step timed inside collect; "
            "the rest of collect is policy inference (one jitted call per step) and host "
            "bookkeeping; the update is waited for",
        },
    }


def section_host(sizes: Sizes) -> dict:
    """Host-adapter training against its raw vector env, per task of ``sizes.host_envs``."""
    reason = host_unavailable()
    if reason is not None:
        log(f"host: skipped ({reason})")
        return {"skipped": reason}
    out = {}
    for name in sizes.host_envs:
        config = host_config(name, sizes.host_unroll.get(name))
        log(
            f"host {name}: tuned preset, {config.num_envs} envs x {config.unroll_length} steps "
            f"({config.vector}), {config.ppo.num_epochs} epochs x {config.ppo.num_minibatches}"
        )
        out[name] = host_measure(config, sizes.host_repeats)
        c, ts = out[name]["train_vs_raw_env"], out[name]["time_split_per_update"]
        log(
            f"  train {c['steps_per_s']:.0f}, raw env {c['raw_env_steps_per_s']:.0f} steps/s "
            f"(x{c['ratio_vs_limit']:.2f}); env {ts['env_share']:.0%}, policy+host "
            f"{ts['policy_and_host_share']:.0%}, update {ts['update_share']:.0%}"
        )
    return out


# ---------------------------------------------------------------------------------- report


def targets(results: dict) -> list[dict]:
    """Every target with its value and whether it is met."""
    rows = []
    for label, r in results.get("fused", {}).items():
        c = r["comparisons"]
        rows.append(_target(f"fused >= 1.25x Brax ({label})", c["ours_vs_brax"], "ratio_vs_brax"))
        for key in c:
            if key.endswith("_vs_clip"):
                pen = key.removesuffix("_vs_clip")
                rows.append(
                    _target(f"{pen} cost <= 10% over clip ({label})", c[key], "cost_over_clip")
                )
    for label, r in results.get("limits", {}).items():
        c = r["train_vs_rollout_limit"]
        if "target" in c:
            rows.append(_target(f"training >= 0.5x rollout-only ({label})", c, "ratio_vs_limit"))
    host = results.get("host", {})
    if "skipped" in host:
        rows.append({"target": "host training >= 0.7x raw vector env", "value": None,
                     "met": None, "note": host["skipped"]})  # fmt: skip
    else:
        for name, r in host.items():
            rows.append(
                _target(
                    f"host training >= 0.7x raw vector env ({name})",
                    r["train_vs_raw_env"],
                    "ratio_vs_limit",
                )  # fmt: skip
            )
    for row in results.get("scaling", {}).get("seeds", []):
        if "target" in row:
            rows.append(
                {
                    "target": row["target"],
                    "value": row["ratio_vs_sequential"],
                    "met": row["met"],
                    "value_cpu_time": row.get("cpu_ratio"),
                    "met_cpu_time": row.get("met_cpu_time"),
                }
            )
    return rows


def _target(name, comparison, key):
    cpu_key = "cpu_cost_over_clip" if key == "cost_over_clip" else "cpu_ratio"
    cpu = comparison.get(cpu_key)
    return {
        "target": name,
        "value": comparison[key],
        "value_cpu_time": cpu,
        "met": comparison["met"],
        "met_cpu_time": comparison.get("met_cpu_time"),
    }


def _mem(m):
    return bu.fmt_bytes(m["peak_bytes"]) if m else "-"


def _s(x):
    return "-" if x is None else f"{x:.1f}"


def _x(x, spec=".2f", suffix="x"):
    """A number for a table cell; ``-`` when missing or not finite."""
    if not isinstance(x, (int, float)) or x != x or x in (float("inf"), float("-inf")):
        return "-"
    return f"{x:{spec}}{suffix}"


def render_markdown(results: dict) -> str:
    """The generated tables of docs/BENCHMARKS.md."""
    m = results["machine"]
    v = m["versions"]
    lines = [
        f"Generated by `{m['command']}` ({results['sizes']} size) on {m['started_utc']}, "
        f"in {results.get('wall_s', 0) / 60:.1f} min.",
        "",
        f"- Machine: {m['cpu']}, {m['cpu_cores_usable']} usable cores, "
        f"{bu.fmt_bytes(m['memory_total_bytes'])} RAM; JAX backend `{m['jax_backend']}` "
        f"({m['device_kind']}); {m['platform']}.",
        f"- Versions: python {m['python']}, "
        + ", ".join(f"{k} {val}" for k, val in v.items() if val)
        + f"; git {str(m['git_commit'])[:10]}{' (dirty)' if m['git_dirty'] else ''}.",
        f"- Each figure: median of {results['repeats']} timed calls after a warm-up; ratios "
        "are medians of pair-by-pair ratios of interleaved runs. Peak memory: XLA "
        "`memory_analysis` of the timed program (arguments + outputs - donated + temporaries).",
        "",
    ]
    rows = targets(results)
    if rows:
        lines += [
            "### Targets",
            "",
            "`met` is judged on the wall-clock value, as specified; the CPU-time value is "
            "the same ratio from process CPU time, which other load on the machine disturbs "
            "far less (see the load table at the end).",
            "",
            "| target | value (wall clock) | met | value (CPU time) | met (CPU time) |",
            "|---|---|---|---|---|",
        ]
        for t in rows:
            val = "-" if t["value"] is None else f"{t['value']:.3g}"
            cpu = "-" if t.get("value_cpu_time") is None else f"{t['value_cpu_time']:.3g}"
            met = {True: "yes", False: "**no**", None: "skipped"}[t["met"]]
            met_cpu = {True: "yes", False: "**no**", None: "-"}[t.get("met_cpu_time")]
            note = f" ({t['note']})" if t.get("note") else ""
            lines.append(f"| {t['target']}{note} | {val} | {met} | {cpu} | {met_cpu} |")
        lines.append("")
    fused = results.get("fused")
    if fused:
        lines += [
            "### 1. Fused trainer vs Brax's PPO trainer (clip penalty, identical settings)",
            "",
            "| setting | ours steps/s | Brax steps/s | ours / Brax | ours / Brax (CPU time) "
            "| compile ours / Brax (s) | peak memory ours / Brax |",
            "|---|---|---|---|---|---|---|",
        ]
        for label, r in fused.items():
            c, runs = r["comparisons"]["ours_vs_brax"], r["runs"]
            o, b = runs["ours_clip"], runs["brax_clip"]
            lines.append(
                f"| {label} | {bu.fmt_rate(c['steps_per_s'])} | "
                f"{bu.fmt_rate(c['brax_steps_per_s'])} | {c['ratio_vs_brax']:.2f}x | "
                f"{_x(c.get('cpu_ratio'))} | "
                f"{_s(o['compile_s'])} / {_s(b['compile_s'])} | "
                f"{_mem(o['memory'])} / {_mem(b['memory'])} |"
            )
        pens = [p for p in PENALTIES[1:] if any(f"{p}_vs_clip" in r["comparisons"]
                                               for r in fused.values())]  # fmt: skip
        if pens:
            lines += [
                "",
                "Penalty cost over clip (our trainer; cost = median of pair-by-pair "
                "clip / penalty steps/s ratios, minus 1; target <= 10%):",
                "",
                "| setting | clip steps/s | "
                + " | ".join(f"{p} steps/s | {p} cost" for p in pens)
                + " | compile "
                + " / ".join(["clip", *pens])
                + " (s) |",
                "|---|---|" + "---|---|" * len(pens) + "---|",
            ]
            for label, r in fused.items():
                c, runs = r["comparisons"], r["runs"]
                have = [p for p in pens if f"{p}_vs_clip" in c]
                if not have:
                    continue
                cells = [label, bu.fmt_rate(c[f"{have[0]}_vs_clip"]["clip_steps_per_s"])]
                for pen in pens:
                    cmp = c.get(f"{pen}_vs_clip")
                    cells += (
                        [bu.fmt_rate(cmp["steps_per_s"]), f"{cmp['cost_over_clip']:+.1%}"]
                        if cmp
                        else ["-", "-"]
                    )
                cells.append(
                    " / ".join(
                        _s(runs.get(f"ours_{q}", {}).get("compile_s")) for q in ["clip", *pens]
                    )
                )
                lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    limits = results.get("limits")
    if limits:
        peak = results.get("matmul_peak", {})
        lines += [
            "### 2. Limits: rollout alone, update alone",
            "",
            f"Matmul rate of this machine: {bu.fmt_flops(peak.get('flops_per_s'))} "
            f"({peak.get('method', '')}); the efficiency column divides the update's matmul "
            "FLOP/s by the `jnp.dot` rate measured in the same rounds, pair by pair.",
            "",
            "| setting | train steps/s | rollout-only steps/s | train / rollout (CPU time) | "
            "per step: rollout / update / train (ms) | update share (CPU time) | "
            "update matmul FLOP/s | of jnp.dot rate (CPU time) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for label, r in limits.items():
            c, ts, uf = (
                r["train_vs_rollout_limit"],
                r["time_split_per_training_step"],
                r["update_flops"],
            )
            lines.append(
                f"| {label} | {bu.fmt_rate(c['steps_per_s'])} | "
                f"{bu.fmt_rate(c['rollout_only_steps_per_s'])} | {c['ratio_vs_limit']:.2f}x "
                f"({_x(c.get('cpu_ratio'))}) | "
                f"{ts['rollout_s'] * 1e3:.1f} / {ts['update_s'] * 1e3:.1f} / "
                f"{ts['train_s'] * 1e3:.1f} | {ts['update_share']:.0%} "
                f"({_x(ts.get('update_share_cpu'), '.0%', '')}) | "
                f"{bu.fmt_flops(uf['flops_per_s'])} | {uf['efficiency_vs_peak']:.0%} "
                f"({_x(uf.get('efficiency_vs_peak_cpu'), '.0%', '')}) |"
            )
        lines.append("")
    scaling = results.get("scaling")
    if scaling:
        lines += [
            f"### 3. Scaling ({scaling['env']}, our networks, clip)",
            "",
            "| num_envs | steps/s | vs smallest | steps per CPU-second | peak memory "
            "| compile (s) |",
            "|---|---|---|---|---|---|",
        ]
        for row in scaling["num_envs"]:
            lines.append(
                f"| {row['num_envs']} | {bu.fmt_rate(row['steps_per_s'])} | "
                f"{row['ratio_vs_smallest']:.2f}x | {bu.fmt_rate(row.get('steps_per_cpu_s'))} | "
                f"{_mem(row['memory'])} | "
                f"{_s(row['compile_s'])} |"
            )
        lines += [
            "",
            "Seeds (whole `train` runs; vmapped: one program over all seeds; sequential: the "
            "one-seed program run once per seed):",
            "",
            "| seeds x envs | vmapped s | sequential s | sequential / vmapped | "
            "incl. compile: vmapped / sequential (s) | vmapped peak memory |",
            "|---|---|---|---|---|---|",
        ]
        for row in scaling["seeds"]:
            seq = row["sequential"]
            if "vmapped" not in row:
                lines.append(
                    f"| 1 x {row['num_envs_per_seed']} | (one program) | {seq['seconds']:.2f} | "
                    f"- | {seq['compile_s'] + seq['seconds']:.1f} | {_mem(seq['memory'])} |"
                )
                continue
            ic = row["including_compile"]
            lines.append(
                f"| {row['num_seeds']} x {row['num_envs_per_seed']} | "
                f"{row['vmapped']['seconds']:.2f} | {seq['seconds']:.2f} | "
                f"{row['ratio_vs_sequential']:.2f}x | {ic['vmapped_s']:.1f} / "
                f"{ic['sequential_s']:.1f} | {_mem(row['vmapped']['memory'])} |"
            )
        lines.append("")
    host = results.get("host")
    if host is not None:
        lines += ["### 4. Host adapter (Gymnasium)", ""]
        if "skipped" in host:
            lines += [f"Skipped: {host['skipped']}", ""]
        else:
            lines += [
                f"`tuned` preset, penalty {HOST_PENALTY}; per update: medians of env stepping "
                "(timed inside collection), the rest of collection (policy inference, host "
                "bookkeeping) and the update.",
                "",
                "| env | envs x unroll (vector) | train steps/s | raw vector env steps/s | "
                "train / raw | per update: env / policy+host / update (s) |",
                "|---|---|---|---|---|---|",
            ]
            for name, r in host.items():
                c, ts, cf = r["train_vs_raw_env"], r["time_split_per_update"], r["config"]
                lines.append(
                    f"| {name} | {cf['num_envs']} x {cf['unroll_length']} ({cf['vector']}) | "
                    f"{bu.fmt_rate(c['steps_per_s'])} | "
                    f"{bu.fmt_rate(c['raw_env_steps_per_s'])} | {c['ratio_vs_limit']:.2f}x | "
                    f"{ts['env_stepping_s']:.2f} / {ts['policy_and_host_s']:.2f} / "
                    f"{ts['update_s']:.2f} |"
                )
            lines.append("")
    times = results.get("section_times")
    if times:
        lines += [
            "Machine load while measuring (other processes share these cores; CPU share = "
            "this process's CPU time / (wall time x cores)):",
            "",
            "| section | wall (s) | CPU share | load average at start / end |",
            "|---|---|---|---|",
        ]
        for name, t in times.items():
            lines.append(
                f"| {name} | {t['wall_s']:.0f} | {t['cpu_share']:.0%} | "
                f"{t['loadavg_start']:.1f} / {t['loadavg_end']:.1f} |"
            )
        lines.append("")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------ main


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="python -m experiments.bench", description=__doc__.split("\n")[0]
    )
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="sizes for a 2-core CPU (< 10 min)")
    size.add_argument("--full", action="store_true", help="published sizes, for a GPU")
    p.add_argument("--out", type=Path, default=Path("runs/bench"), help="folder for bench.json")
    p.add_argument(
        "--sections", default=",".join(SECTIONS),
        help=f"comma-separated subset of {','.join(SECTIONS)}",
    )  # fmt: skip
    p.add_argument("--repeats", type=int, default=None, help="timed repeats per figure")
    p.add_argument("--doc", type=Path, default=DEFAULT_DOC, help="Markdown file to update")
    p.add_argument("--no-doc", action="store_true", help="do not touch the Markdown file")
    p.add_argument(
        "--from-json", type=Path, default=None, metavar="BENCH_JSON",
        help="measure nothing: rewrite the Markdown tables from an earlier bench.json",
    )  # fmt: skip
    args = p.parse_args(argv)
    sections = [x.strip() for x in args.sections.split(",") if x.strip()]
    bad = sorted(set(sections) - set(SECTIONS))
    if bad or not sections:
        p.error(f"invalid sections {bad or sections}; valid choices are {list(SECTIONS)}")
    args.sections = sections
    if args.repeats is not None and args.repeats < 1:
        p.error("--repeats must be >= 1")
    return args


def run(sizes: Sizes, sections: Sequence[str], out_dir: Path, argv: Sequence[str],
        doc: Path | None = None) -> dict:  # fmt: skip
    """Runs ``sections`` at ``sizes``; writes ``out_dir/bench.json`` (and ``doc``)."""
    t0 = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    results = {
        "machine": bu.machine_info(argv),
        "sizes": sizes.name,
        "repeats": sizes.repeats,
        "sections": list(sections),
    }

    def save():
        results["wall_s"] = time.perf_counter() - t0
        results["max_rss_bytes"] = bu.max_rss_bytes()
        (out_dir / "bench.json").write_text(json.dumps(bu.to_jsonable(results), indent=2))

    cache = {}
    times = results["section_times"] = {}
    cores = results["machine"]["cpu_cores_usable"] or 1

    def section(name, fn, *args):
        load0, c0, t0 = os.getloadavg()[0], time.process_time(), time.perf_counter()
        results[name] = fn(*args)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        times[name] = {
            "wall_s": wall,
            "cpu_s": cpu,
            "cpu_share": cpu / (wall * cores),
            "loadavg_start": load0,
            "loadavg_end": os.getloadavg()[0],
        }
        save()

    if "limits" in sections:
        log(f"matmul peak, sizes {sizes.matmul_sizes}")
        section("matmul_peak", bu.measure_matmul_peak, sizes.matmul_sizes, sizes.repeats)
        log(f"  {bu.fmt_flops(results['matmul_peak']['flops_per_s'])}")
    if "fused" in sections:
        section("fused", section_fused, sizes, cache)
    if "limits" in sections:
        section("limits", section_limits, sizes, cache, results["matmul_peak"])
    if "scaling" in sections:
        section("scaling", section_scaling, sizes, cache)
    cache.clear()
    if "host" in sections:
        section("host", section_host, sizes)
    results["targets"] = targets(results)
    save()
    if doc is not None:
        bu.write_generated_section(doc, render_markdown(results))
    log(f"done in {results['wall_s']:.0f} s: {out_dir / 'bench.json'}")
    return results


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    if args.from_json is not None:
        results = json.loads(args.from_json.read_text())
        bu.write_generated_section(args.doc, render_markdown(results))
        log(f"tables of {args.from_json} written to {args.doc}")
        return
    full = args.full or (not args.quick and jax.default_backend() != "cpu")
    sizes = full_sizes() if full else quick_sizes()
    if args.repeats is not None:
        sizes = dataclasses.replace(sizes, repeats=args.repeats)
    log(f"{sizes.name} sizes on {jax.default_backend()}; sections {','.join(args.sections)}")
    warnings.filterwarnings("ignore", message=".*Brax System.*")
    run(sizes, args.sections, args.out, argv, None if args.no_doc else args.doc)


if __name__ == "__main__":
    main()
