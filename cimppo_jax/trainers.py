"""The table of trainers: a trainer's name -> the task kind it trains and its entry module.

Every trainer of the project is one :class:`Trainer` row here; its package's ``entry``
module defines the config class and the four functions the planners call, under the same
names for every trainer:

* ``CONFIG``: the trainer's config class (a run directory's ``config.json`` is read back
  into it);
* ``preset(env, penalty, request) -> config``: the trainer's preset config for ``env``
  with ``penalty`` (a :class:`~cimppo_jax.PenaltyConfig`) as its penalty (a trainer may
  set a field of it, as Brax sets KL-PPO's ``d_targ``), sized by ``request``
  (:class:`PresetRequest`);
* ``finish(config) -> config``: the config once every flag is applied (a trainer whose
  config is another trainer's, converted, converts it here);
* ``preflight(config, rows, devices, placement)``: the checks that can fail before anything
  is written (a one-line ``ValueError``);
* ``run(config, seeds, *, out_dir, ids, resume, options, grid, loggers, devices,
  placement, video) -> RunResult``: one run (``video``: a :class:`VideoRequest` or
  ``None``);
* optionally ``precompile(config, seeds, *, chunk_lengths, grid, devices, placement)``:
  compile what that run will call, without training (a sweep overlaps it with the run
  before).

The sweep, the fair comparison and the evaluation look a trainer up here and call its
entry: nothing else dispatches on trainer names. A new trainer is its package with an
``entry`` module and one row below. The entry modules are imported on first use, so
reading the table loads no backend.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Mapping
from types import MappingProxyType


@dataclasses.dataclass(frozen=True)
class PresetRequest:
    """What a planner asks of a trainer's preset (each trainer reads the fields it uses).

    Attributes:
      preset: the Gymnasium presets' name (``"tuned"``, ``"paper"``, ...).
      total_steps: env steps per run, or ``None`` for the preset's.
      eval_episodes: deterministic episodes per evaluation and seed (Gymnasium tasks).
      num_eval_envs: evaluation episodes, one env each (Brax).
      brax_backend: the Brax physics backend, or ``None`` for the preset's.
      env_block: envs per vmapped block of the Brax rollout, or ``None`` for the preset's.
      gym_vector: how the host steps its Gymnasium envs (``"sync"`` or ``"async"``).
    """

    preset: str = "tuned"
    total_steps: int | None = None
    eval_episodes: int = 10
    num_eval_envs: int = 128
    brax_backend: str | None = None
    env_block: int | None = None
    gym_vector: str = "sync"


@dataclasses.dataclass(frozen=True)
class VideoRequest:
    """One deterministic episode of a run's first row, recorded once the run has finished
    (or while it runs, where the trainer records on the host).

    Attributes:
      stem: the video's path without its extension (the trainer adds ``.gif`` or
        ``.html``).
      run: the run's name, which its policy files carry (:func:`cimppo_jax.load_policy`).
      seed: the seed of the row to record.
      point: that row's grid point (``{}``: no grid).
    """

    stem: str
    run: str
    seed: int
    point: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Trainer:
    """One trainer.

    Attributes:
      name: the name a run's ``kind`` and ``--backend`` take.
      tasks: the kind of task it trains: ``"brax"`` (Brax envs) or ``"gym"`` (Gymnasium
        tasks).
      entry: the module that defines ``CONFIG``, ``preset``, ``finish``, ``preflight`` and
        ``run``.
      summary: one line for help texts.
      records_video: whether a run can record a video (``--video``).
      host_episodes: whether its policies play Gymnasium episodes on the host (the
        evaluation replays them there; a Brax policy is evaluated in Brax).
      episode_curves: whether its rows count the episodes ended so far (``episodes``), so
        that its curves are drawn against episodes too (Fig. 5's x-axis).
      preset_from: another trainer whose ``preset`` this one's starts from (its ``finish``
        converts the config), or ``None``: its entry defines ``preset``.
      shares_programs: whether runs whose configs have equal static fields reuse, in one
        process, the programs the first compiled (the traced hyper-parameters are
        arguments), so that a sweep may train a task's penalties as one switched
        penalty (:mod:`cimppo_jax.penalties.switch`).
    """

    name: str
    tasks: str
    entry: str
    summary: str = ""
    records_video: bool = True
    host_episodes: bool = True
    episode_curves: bool = False
    preset_from: str | None = None
    shares_programs: bool = False

    def _get(self, name):
        return getattr(importlib.import_module(self.entry), name)

    def config_class(self) -> type:
        return self._get("CONFIG")

    def preset(self, env: str, penalty, request: PresetRequest):
        if self.preset_from is not None:
            return get_trainer(self.preset_from).preset(env, penalty, request)
        return self._get("preset")(env, penalty, request)

    def finish(self, config):
        return self._get("finish")(config)

    def preflight(self, config, rows: int, devices=None, placement: str = "envs") -> None:
        self._get("preflight")(config, rows, devices, placement)

    def run(self, config, seeds, **kwargs):
        return self._get("run")(config, seeds, **kwargs)

    def can_precompile(self) -> bool:
        return hasattr(importlib.import_module(self.entry), "precompile")

    def precompile(self, config, seeds, **kwargs) -> None:
        """The entry's ``precompile`` (a trainer without one: nothing to do)."""
        if self.can_precompile():
            self._get("precompile")(config, seeds, **kwargs)


_REGISTRY: dict[str, Trainer] = {}

#: Read-only live view of the registered trainers, ``name -> Trainer``.
TRAINERS: Mapping[str, Trainer] = MappingProxyType(_REGISTRY)


def register_trainer(trainer: Trainer, *, replace: bool = False) -> Trainer:
    """Adds ``trainer`` to the table (``replace=True`` to redefine an existing name)."""
    if trainer.name in _REGISTRY and not replace:
        raise ValueError(f"trainer {trainer.name!r} is already registered; pass replace=True")
    _REGISTRY[trainer.name] = trainer
    return trainer


def unregister_trainer(name: str) -> None:
    """Removes a registered trainer (for tests and interactive experiments)."""
    get_trainer(name)
    del _REGISTRY[name]


def get_trainer(name: str) -> Trainer:
    """The registered :class:`Trainer` called ``name``; ``ValueError`` lists the valid names."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"invalid trainer {name!r}; valid choices are {list(_REGISTRY)}") from None


def trainers_for(tasks: str) -> list[str]:
    """The trainers of a task kind, the default (the one named like the kind) first."""
    names = [n for n, t in _REGISTRY.items() if t.tasks == tasks]
    return sorted(names, key=lambda n: n != tasks)


register_trainer(
    Trainer(
        "brax",
        "brax",
        "cimppo_jax.brax.entry",
        "Brax envs, fused",
        host_episodes=False,
        shares_programs=True,
    )
)
register_trainer(
    Trainer(
        "gym", "gym", "cimppo_jax.gym.entry", "Gymnasium tasks, host adapter", episode_curves=True
    )
)
register_trainer(
    Trainer(
        "envpool",
        "gym",
        "cimppo_jax.envpool.entry",
        "Gymnasium tasks, fused on envpool's C++ ports",
        records_video=False,
        preset_from="gym",  # the same presets, fused
    )
)
