"""A resolved run: everything one training of one sweep cell reads, said once.

The planner (:func:`cimppo_jax.sweep.plan.plan`) resolves each cell of a sweep into a
:class:`Run`: its trainer, task, label, kernel, the validated config (every grid point
checked against it), its seeds, its grid, its options and its program layout. The run, the
compilation ahead of it, the loggers and ``config.json`` (:meth:`Run.record`) then all
read the same record; nothing re-derives a value from the command line.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from cimppo_jax.runs.loop import UNRECORDED_OPTIONS, RunOptions


@dataclasses.dataclass(frozen=True)
class Run:
    """One resolved run.

    Attributes:
      kind: its trainer (:mod:`cimppo_jax.trainers`: ``"brax"``, ``"gym"``, ``"envpool"``).
      env: its task.
      penalty: its run label (:mod:`cimppo_jax.penalties.labels`).
      kernel: the kernel its rows are labelled with (the CIM kernel of a CIM form).
      config: the validated trainer config (``TrainConfig``, ``GymTrainConfig``, ...).
      seeds: the seeds its rows train.
      grid: ``{field: values}`` of the swept hyper-parameters (``{}``: none); its rows are
        :attr:`points` x :attr:`seeds`.
      options: how the host drives it (:class:`~cimppo_jax.runs.loop.RunOptions`).
      devices, placement: its program's device layout (:mod:`cimppo_jax.brax.mesh`).
    """

    kind: str
    env: str
    penalty: str
    kernel: str
    config: Any
    seeds: tuple[int, ...]
    options: RunOptions
    grid: Mapping[str, tuple[float, ...]] = dataclasses.field(
        default_factory=lambda: MappingProxyType({})
    )
    devices: int | None = None
    placement: str = "envs"

    def __post_init__(self):
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        grid = {k: tuple(v) for k, v in self.grid.items()}
        object.__setattr__(self, "grid", MappingProxyType(grid))

    @property
    def name(self) -> str:
        """Its name: ``<env>_<penalty>_<kernel>``, its checkpoint directory."""
        return f"{self.env}_{self.penalty}_{self.kernel}"

    @property
    def ids(self) -> dict:
        """The id columns of its rows."""
        return {"env": self.env, "penalty": self.penalty, "kernel": self.kernel}

    @property
    def points(self) -> list[dict]:
        """Its grid points, point-major (``[{}]`` without a grid)."""
        from cimppo_jax.ppo.grid import grid_points

        return grid_points(dict(self.grid)) if self.grid else [{}]

    @classmethod
    def of_config(cls, kind: str, config, seeds, options: RunOptions, **layout) -> Run:
        """The run of ``config`` on trainer ``kind``, its ids read from the config (its env,
        its penalty, or a switched penalty's member, and its kernel)."""
        from cimppo_jax.ppo.rows import default_ids

        ids = default_ids(config)
        env, penalty, kernel = ids["env"], ids["penalty"], ids["kernel"]
        return cls(
            kind, env, penalty, kernel, config=config, seeds=seeds, options=options, **layout
        )

    def train(self, out_dir, *, resume: bool = False, loggers=None, video=None):
        """Trains it into ``out_dir`` with its trainer (:mod:`cimppo_jax.trainers`); returns
        the trainer's result (:class:`~cimppo_jax.runs.loop.RunResult`)."""
        from cimppo_jax.trainers import get_trainer

        return get_trainer(self.kind).run(
            self.config,
            list(self.seeds),
            **self.program_args(),
            out_dir=out_dir,
            resume=resume,
            ids=self.ids,
            options=self.options,
            loggers=loggers,
            video=video,
        )

    def program_args(self) -> dict:
        """The trainer arguments besides config and seeds that shape its programs: the same
        for its run and for compiling it ahead."""
        grid = {k: list(v) for k, v in self.grid.items()} or None
        return dict(grid=grid, devices=self.devices, placement=self.placement)

    def chunk_lengths(self) -> tuple[int, ...]:
        """The chunk lengths it calls: the chunk and the remainder."""
        chunk = self.options.chunk_updates
        rest = self.config.num_updates % chunk
        return (chunk, rest) if rest else (chunk,)

    @classmethod
    def from_record(cls, record: Mapping) -> Run:
        """The run a ``config.json`` record (:meth:`record`) describes, its config rebuilt
        as its trainer's config class; options not recorded take their defaults."""
        from cimppo_jax.runs.configio import config_from_dict
        from cimppo_jax.trainers import get_trainer

        config = config_from_dict(get_trainer(record["kind"]).config_class(), record["config"])
        fields = {f.name for f in dataclasses.fields(RunOptions)}
        options = {k: v for k, v in record.get("options", {}).items() if k in fields}
        return cls(
            record["kind"],
            record["env"],
            record["penalty"],
            record["kernel"],
            config=config,
            seeds=record["seeds"],
            options=RunOptions(**options),
            grid=record.get("grid") or {},
        )

    def record(self) -> dict:
        """What ``config.json`` holds of it: ids, seeds, the options that change what runs,
        the resolved config and, with a grid, its axes and points."""
        from cimppo_jax.runs.configio import config_to_dict

        options = dataclasses.asdict(self.options)
        for key in (*UNRECORDED_OPTIONS, "tensorboard"):  # shown, watched or saved only
            options.pop(key)
        record = {
            "name": self.name,
            "kind": self.kind,
            "env": self.env,
            "penalty": self.penalty,
            "kernel": self.kernel,
            "seeds": list(self.seeds),
            "options": options,
            "config": config_to_dict(self.config),
        }
        if self.grid:  # the swept fields' values override the config's, point by point
            record["grid"] = {k: list(v) for k, v in self.grid.items()}
            record["grid_points"] = self.points
        return record
