"""The trainer table: every trainer's entry defines what the planners call, names are
checked in one line, and a trainer added to the table is planned and run by the sweep
with no other change."""

from __future__ import annotations

import importlib
import sys
import types

import pytest

from cimppo_jax.sweep.runner import run_cell
from cimppo_jax.trainers import (
    TRAINERS,
    Trainer,
    get_trainer,
    register_trainer,
    trainers_for,
    unregister_trainer,
)
from experiments import sweep


def test_every_entry_defines_what_the_planners_call():
    for name, t in TRAINERS.items():
        entry = importlib.import_module(t.entry)
        needed = ["CONFIG", "finish", "preflight", "run"]
        needed += [] if t.preset_from else ["preset"]
        assert all(callable(getattr(entry, n, None)) for n in needed), name
    assert trainers_for("gym") == ["gym", "envpool"] and trainers_for("brax") == ["brax"]
    with pytest.raises(ValueError, match=r"invalid trainer 'jax'; valid choices are \['brax'"):
        get_trainer("jax")
    with pytest.raises(ValueError, match="already registered"):
        register_trainer(TRAINERS["gym"])


def test_a_new_trainer_is_one_row_and_its_entry(monkeypatch):
    calls = []
    gym = importlib.import_module("cimppo_jax.gym.entry")
    fake = types.ModuleType("fake_entry")
    fake.CONFIG = gym.CONFIG
    fake.preset, fake.finish = gym.preset, gym.finish
    fake.preflight = lambda config, rows, devices, placement: calls.append(("check", rows))
    fake.run = lambda config, seeds, **kw: calls.append(("run", list(seeds), kw["ids"]))
    monkeypatch.setitem(sys.modules, "fake_entry", fake)
    register_trainer(Trainer("fake", "gym", "fake_entry", "a test's"))
    try:
        spec = sweep.parse_spec(["--env", "Pendulum-v1", "--backend", "fake", "--seeds", "2"])
        runs = sweep.plan(spec)
        assert [r.kind for r in runs] == ["fake"] * 3 and calls[0] == ("check", 2)
        run_cell(spec, runs[0], "/nonexistent/never-written")
        assert calls[-1] == (
            "run",
            [0, 1],
            {"env": "Pendulum-v1", "penalty": "clip", "kernel": runs[0].kernel},
        )
    finally:
        unregister_trainer("fake")
    with pytest.raises(ValueError, match=r"invalid --backend 'fake'"):
        sweep.trainer_of("gym", "Pendulum-v1", "fake")
