"""A sweep as data: :class:`SweepSpec` (what the command line says) and :class:`Cell` (one run).

The command line builds a spec (``experiments.sweep``'s ``parse_spec``); scripts build
one directly. Every other part of the sweep reads the spec, never an ``argparse``
namespace. Flags for the configs' fields are generated from the fields:

- :func:`hyperparam_flags`: every traced number of ``TRACED`` (``--alpha``, ``--actor-lr``;
  several values make a grid), in ``SweepSpec.hparams``;
- :func:`static_flags`: the static PPO settings of :class:`~cimppo_jax.ppo.config.PPOConfig`,
  its :class:`~cimppo_jax.ppo.networks.NetworkConfig` and the episode limit
  (``--num-epochs``, ``--max-grad-norm``, ``--anneal-lr``, ``--actor-widths``,
  ``--max-episode-steps``, ...), in ``SweepSpec.static``.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import NamedTuple

from cimppo_jax.penalties.cim import DEFAULT_CIM_VARIANT
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.config import Hyperparams, PPOConfig, RolloutConfig
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.runs.configio import traced_fields
from cimppo_jax.runs.loop import check_checkpoint_interval
from cimppo_jax.runs.watchdog import (
    DEFAULT_STALL_FACTOR,
    DEFAULT_STALL_TIMEOUT,
    check_stall_options,
)

#: The config classes whose traced numbers get a flag each, and where a run's config holds
#: them (``config.hparams``, ``config.hparams.penalty``).
TRACED = ((Hyperparams, ("hparams",)), (PenaltyConfig, ("hparams", "penalty")))
#: The config classes whose static fields get a flag each (one value; not a grid), where a
#: run's config holds them, and the fields set otherwise (``--num-minibatches``: the size
#: rule) or not at all.
STATIC = (
    (PPOConfig, ("ppo",), ("num_minibatches", "network")),
    (NetworkConfig, ("ppo", "network"), ()),
    (RolloutConfig, (), ("num_envs", "unroll_length", "total_steps", "num_eval_episodes",
                         "ppo", "hparams")),
)  # fmt: skip
#: The sweep's ``--checkpoint-interval`` (seconds): short chunks would otherwise spend more
#: time saving than training (docs/BENCHMARKS.md, "The main job's time").
CHECKPOINT_INTERVAL = 30.0
#: Flags that do not change results: a resumed run may differ in them.
RUN_ONLY = (
    "resume", "no_progress", "tensorboard", "track", "wandb_project", "wandb_entity",
    "logger", "devices", "placement", "argv", "stall_timeout", "stall_factor",
    "checkpoint_interval",
)  # fmt: skip


class Cell(NamedTuple):
    """One run of a sweep: its trainer (``"brax"``, ``"gym"`` or ``"envpool"``), task,
    penalty label and kernel."""

    kind: str
    env: str
    penalty: str
    kernel: str

    @property
    def name(self) -> str:
        """The run's name: its checkpoint directory under ``checkpoints/``."""
        return "_".join(self[1:])


def hyperparam_flags() -> list[tuple[str, type, tuple[str, ...]]]:
    """``[(field, class, path)]``: one flag ``--field-name`` per traced field of ``TRACED``."""
    out, seen = [], {}
    for cls, path in TRACED:
        for name in traced_fields(cls):
            if name in seen:  # two classes with one field name: one flag cannot set both
                raise ValueError(f"field {name!r} is in both {seen[name]} and {cls.__name__}")
            seen[name] = cls.__name__
            out.append((name, cls, path))
    return out


def static_flags() -> list[tuple[str, type, tuple[str, ...], object]]:
    """``[(field, class, path, type)]``: one flag per static field of ``STATIC``."""
    out = []
    for cls, path, skip in STATIC:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.init and f.name not in skip:
                out.append((f.name, cls, path, hints[f.name]))
    return out


def flag_name(field: str) -> str:
    return "--" + field.replace("_", "-")


def _render(flag: str, value) -> list[str]:
    if isinstance(value, bool):  # store_true flags are never False here (their default)
        return [flag if value else "--no-" + flag[2:]]
    if isinstance(value, (list, tuple)):
        return [flag, *(f"{x:g}" if isinstance(x, float) else str(x) for x in value)]
    return [flag, f"{value:g}" if isinstance(value, float) else str(value)]


@dataclasses.dataclass
class SweepSpec:
    """Everything a sweep runs: tasks x penalties x kernels x seeds, and the settings.

    ``hparams``: the traced hyper-parameters given (``{field: value}``, or a list of values:
    a grid); ``static``: the static PPO / network / episode settings given. A field not
    given keeps the preset's value. The other fields are the sweep's flags, of the same
    names (``python -m experiments.sweep --help``).
    """

    env: list[str] = dataclasses.field(default_factory=lambda: ["inverted_pendulum"])
    penalty: list[str] = dataclasses.field(default_factory=lambda: ["all"])
    kernel: list[str] | None = None
    seeds: int = 2
    seed_offset: int = 0
    total_steps: int | None = None
    preset: str = "tuned"
    backend: str = "auto"
    out: str | None = None
    resume: bool = False
    num_envs: int | None = None
    unroll_length: int | None = None
    num_minibatches: int | None = None
    brax_backend: str | None = None
    env_block: int | None = None
    cim_variant: str = DEFAULT_CIM_VARIANT
    sigma_rule: str = "fixed"
    estimator: str | None = None
    squared: bool | None = None
    chunk_updates: int | None = None
    eval_every: int | None = None
    num_eval_envs: int = 16
    tensorboard: bool = False
    track: bool = False
    wandb_project: str | None = None
    wandb_entity: str | None = None
    logger: list[str] | None = None
    devices: int | None = None
    placement: str = "envs"
    no_progress: bool = False
    gym_vector: str = "sync"
    eval_episodes: int = 10
    video: bool = False
    stall_timeout: float | None = DEFAULT_STALL_TIMEOUT
    stall_factor: float = DEFAULT_STALL_FACTOR
    checkpoint_interval: float = CHECKPOINT_INTERVAL
    separate_programs: bool = False
    hparams: dict = dataclasses.field(default_factory=dict)
    static: dict = dataclasses.field(default_factory=dict)
    argv: list[str] = dataclasses.field(default_factory=list)

    def __post_init__(self):
        if isinstance(self.track, str):  # `--track PROJECT`: the project named on the flag
            if self.wandb_project not in (None, self.track):
                raise ValueError(
                    f"--track {self.track} and --wandb-project {self.wandb_project} name "
                    "two projects; give one"
                )
            self.wandb_project, self.track = self.track, True
        self.track = bool(self.track)
        check_stall_options(self.stall_timeout, self.stall_factor)
        check_checkpoint_interval(self.checkpoint_interval)
        for name in ("wandb_project", "wandb_entity"):
            if getattr(self, name) is not None and not self.track:
                raise ValueError(f"{flag_name(name)} needs --track")
        known = {n for n, _, _ in hyperparam_flags()}
        unknown = sorted(set(self.hparams) - known)
        if unknown:
            raise ValueError(f"unknown hyper-parameter {unknown[0]!r}; valid: {sorted(known)}")
        known_static = {n for n, _, _, _ in static_flags()}
        unknown = sorted(set(self.static) - known_static)
        if unknown:
            raise ValueError(f"unknown PPO setting {unknown[0]!r}; valid: {sorted(known_static)}")
        # JSON and argparse give lists; a static config field is hashed, so a tuple.
        self.static = {k: tuple(v) if isinstance(v, list) else v for k, v in self.static.items()}
        # One value as a number (the form older config.json files hold), several as a list.
        for name, v in list(self.hparams.items()):
            values = [float(x) for x in v] if isinstance(v, (list, tuple)) else [float(v)]
            self.hparams[name] = values[0] if len(values) == 1 else values

    def hparam_values(self, field: str) -> list[float] | None:
        """The values given for a traced field (``None``: not given, the preset's)."""
        v = self.hparams.get(field)
        if v is None:
            return None
        return list(v) if isinstance(v, list) else [v]

    def to_argv(self) -> list[str]:
        """The command line of this spec: ``argv`` when it came from one, else the flags
        that differ from the defaults (what ``config.json`` records as the command)."""
        if self.argv:
            return list(self.argv)
        out = []
        for f in dataclasses.fields(self):
            if f.name in ("hparams", "static", "argv"):
                continue
            v = getattr(self, f.name)
            d = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            if v == d:
                continue
            flag = "--seed" if f.name == "seed_offset" else flag_name(f.name)
            out += [flag, "off"] if f.name == "stall_timeout" and v is None else _render(flag, v)
        for name, v in (*self.hparams.items(), *self.static.items()):
            out += _render(flag_name(name), v)
        if self.total_steps is None:  # the presets' budgets: the command line's is quick
            out += ["--budget", "full"]
        return out

    def comparable(self) -> dict:
        """The flat record of ``config.json``'s ``"args"``: every flag's value, by its name,
        except those that do not change what runs."""
        plain = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in ("hparams", "static")
        }
        plain.update({n: self.hparams.get(n) for n, _, _ in hyperparam_flags()})
        plain.update({n: self.static.get(n) for n, _, _, _ in static_flags()})
        return {k: v for k, v in sorted(plain.items()) if k not in (*RUN_ONLY, "out")}

    @classmethod
    def from_flat(cls, flat: dict) -> SweepSpec:
        """The spec of a flat ``{flag: value}`` (an ``argparse`` namespace's or a recorded
        ``"args"``); ``None`` values are flags not given."""
        hp = {n for n, _, _ in hyperparam_flags()}
        st = {n for n, _, _, _ in static_flags()}
        own = {f.name for f in dataclasses.fields(cls)} - {"hparams", "static"}
        unknown = sorted(set(flat) - hp - st - own)
        if unknown:
            raise ValueError(f"unknown sweep setting {unknown[0]!r}")
        return cls(
            **{k: v for k, v in flat.items() if k in own},
            hparams={k: v for k, v in flat.items() if k in hp and v is not None},
            static={k: v for k, v in flat.items() if k in st and v is not None},
        )
