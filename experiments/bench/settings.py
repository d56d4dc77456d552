"""What a benchmark run measures: training settings, networks and the run's sizes.

Plain descriptions, no cimppo_jax configs: :mod:`experiments.bench.configs` turns a
:class:`Setting` into the trainers' configs.
"""

from __future__ import annotations

import dataclasses

import jax

PENALTIES = ("clip", "kl", "cim")
# the Box2D tasks whose envpool updates the update section times
UPDATE_ENVS = (
    "Pendulum-v1",
    "LunarLanderContinuous-v3",
    "BipedalWalker-v3",
    "BipedalWalkerHardcore-v3",
)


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

    def __post_init__(self):
        if self.net not in NETS:
            raise ValueError(f"invalid net {self.net!r}; valid choices are {list(NETS)}")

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
    limit_targets: tuple  # labels of the Settings the rollout-limit target applies to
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
    scaling_reference: int = 1024  # the largest num_envs is compared with this one
    scaling_minibatches: int = 32
    scaling_epochs: int = 4
    fused_targets: tuple | None = None  # labels the x-Brax target applies to (None: all)
    fused_target: float = 3.5  # ours / Brax's trainer (issue 31; 3.0 before)
    penalties: tuple = PENALTIES  # ours, each against clip (clip is always run)
    penalty_envs: tuple | None = None  # envs whose fused Settings run them (None: all)
    backends: tuple = ("generalized", "positional", "mjx")
    backend_envs: tuple | None = None  # None: the Brax presets' envs (and hopper)
    backend_num_envs: int | None = None  # None: each env's preset num_envs
    backend_steps: int = 20  # env steps per timed call
    backend_repeats: int = 3
    device_counts: tuple = (1, 2, 4)  # forced CPU host devices of the devices section
    # env, num_envs, unroll_length, num_minibatches of the devices section's train step
    device_setting: tuple = ("inverted_pendulum", 256, 5, 32)
    device_repeats: int = 3
    # env, physics backend, rows, steps per call of the cliff section (a preset env each)
    cliff_envs: tuple = (
        ("inverted_pendulum", "generalized", 4096, 10),
        ("inverted_pendulum", "mjx", 4096, 10),
        ("inverted_double_pendulum", "generalized", 4096, 10),
        ("ant", "generalized", 2048, 4),
    )
    cliff_blocks: tuple = (128, 256, 512, 1024, 2048)  # below rows; rows itself is "all"
    cliff_repeats: int = 3
    # the update section: Brax settings, envpool tasks (``tuned`` preset), grid sizes
    update_brax: tuple = ()
    update_envs: tuple = ()
    update_rows: tuple = (1, 16)
    update_unroll: int | None = None  # a shorter unroll than the presets' (same minibatches)
    update_repeats: int = 5
    update_env_steps: int = 64  # envpool steps per timed call (the rate for the batch)
    update_train_envs: tuple = ()  # envpool tasks whose whole training step is timed too
    update_train_repeats: int = 5
    update_host_envs: tuple = ()  # envpool tasks whose training is timed against the host's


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
        # Brax's published setting; ant's physics is the same in both trainers and has no
        # cliff at 512 envs, so nothing but the update could differ there
        fused_targets=(ip.label,),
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
        backend_num_envs=256,  # the presets' 512-2048 envs of ant take minutes on a CPU
        update_brax=(ip,),
        update_envs=UPDATE_ENVS,
        update_unroll=256,  # BipedalWalker's 2048 would make one 16-row update ~30 s here
        update_train_envs=("BipedalWalker-v3",),
        update_train_repeats=3,
        update_host_envs=("Pendulum-v1",),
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
        fused_targets=(ip.label,),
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
        backend_steps=100,
        backend_repeats=5,
        device_setting=("inverted_pendulum", 2048, 5, 32),
        device_repeats=5,
        cliff_envs=(
            ("inverted_pendulum", "generalized", 16384, 20),
            ("inverted_pendulum", "mjx", 16384, 20),
            ("inverted_double_pendulum", "generalized", 16384, 20),
            ("ant", "generalized", 8192, 10),
        ),
        cliff_blocks=(512, 1024, 2048, 4096, 8192),
        cliff_repeats=5,
        update_brax=(ip,),
        update_envs=UPDATE_ENVS,
        update_repeats=10,
        update_env_steps=256,
        update_train_envs=("BipedalWalker-v3",),
        update_host_envs=("Pendulum-v1",),
    )


#: MuJoCo Playground's DM Control tasks at the project's CPU preset of them
#: (cimppo_jax.brax.presets.PLAYGROUND_CPU: 256 envs, 4 epochs) and Playground's published
#: unroll (30), minibatches (32), episode length (1000) and Brax PPO's networks.
PLAYGROUND_TASKS = ("CartpoleSwingup", "CheetahRun")


def playground_sizes() -> Sizes:
    """``--playground``: the cliff, fused and limits sections on :data:`PLAYGROUND_TASKS`
    (needs the playground extra); target: ours >= 2x Brax's trainer (issue 33). The cliff
    section steps Playground's published 2048 envs."""
    fused = tuple(
        Setting(task, 256, 30, 1, net="brax", num_minibatches=32, backend="mjx")
        for task in PLAYGROUND_TASKS
    )
    return dataclasses.replace(
        quick_sizes(),
        name="playground",
        repeats=5,
        fused=fused,
        limits=fused,
        limit_targets=(),
        penalty_envs=(),
        fused_targets=None,
        fused_target=2.0,
        cliff_envs=(("CartpoleSwingup", "mjx", 2048, 10), ("CheetahRun", "mjx", 2048, 4)),
        cliff_blocks=(128, 256, 512, 1024),
    )
