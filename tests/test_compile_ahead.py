"""The sweep compiles each run after the first in a background thread, in order, while the
runs before it train; a failure there is left for the run itself to report."""

from __future__ import annotations

import threading
import types

import pytest

from cimppo_jax.sweep import runner as sweep_run
from cimppo_jax.sweep.run import Run
from cimppo_jax.sweep.spec import SweepSpec
from experiments import sweep


class FakeTrainer:
    def __init__(self, can=True, fail_on=(), shares_programs=False):
        self.can, self.fail_on, self.calls = can, fail_on, []
        self.shares_programs = shares_programs

    def can_precompile(self):
        return self.can

    def precompile(self, config, seeds, **kwargs):
        self.calls.append((config.name, threading.current_thread().name, seeds, kwargs))
        if config.name in self.fail_on:
            raise RuntimeError("no such program")


def _runs(spec, configs):
    return [
        Run("brax", "inverted_pendulum", p, "biweight", config=c, seeds=sweep.seeds_of(spec),
            options=sweep.run_options(spec, c.num_updates))
        for p, c in zip(("clip", "kl", "cim"), configs, strict=False)
    ]  # fmt: skip


def _ahead(monkeypatch, trainer, spec, n=3, configs=None):
    monkeypatch.setattr(sweep_run, "get_trainer", lambda kind: trainer)
    default = [types.SimpleNamespace(name=p, num_updates=61) for p in ("clip", "kl", "cim")]
    configs = default[:n] if configs is None else configs
    ready = sweep_run.compile_ahead(spec, _runs(spec, configs))
    assert all(e.wait(30) for e in ready)
    return ready


def test_every_run_after_the_first_compiles_ahead_in_order_in_one_thread(monkeypatch):
    trainer = FakeTrainer()
    _ahead(monkeypatch, trainer, SweepSpec(seeds=2))
    assert [(c[0], c[1], c[2]) for c in trainer.calls] == [
        ("kl", "compile-ahead", [0, 1]),
        ("cim", "compile-ahead", [0, 1]),
    ]
    assert trainer.calls[0][3] == dict(chunk_lengths=(1,), grid=None, devices=None,
                                       placement="envs")  # fmt: skip


def test_a_failed_compilation_ahead_sets_its_event_and_the_next_still_runs(monkeypatch):
    trainer = FakeTrainer(fail_on=("kl",))
    _ahead(monkeypatch, trainer, SweepSpec())
    assert [c[0] for c in trainer.calls] == ["kl", "cim"]


def test_a_run_that_shares_an_earlier_runs_programs_compiles_nothing_ahead(monkeypatch):
    """On a trainer that shares programs between runs of equal static settings, the second
    and third members of one switched penalty need no compilation of their own (it would
    only repeat, beside the first run, what the first run compiles); a run of other static
    settings still compiles ahead."""
    from cimppo_jax import PenaltyConfig

    def config(name, member=0.0, kernel="biweight"):
        pen = PenaltyConfig(penalty=name, kernel=kernel, member=member)
        return types.SimpleNamespace(name=f"{name}/{member}", pen=pen, num_updates=61)

    configs = [config("clip+kl", 0.0), config("clip+kl", 1.0), config("cim", kernel="gaussian")]

    class Tree(types.SimpleNamespace):  # a config whose structure is its penalty's
        pass

    import jax

    jax.tree_util.register_pytree_node(Tree, lambda t: ((t.pen,), None), lambda _, c: c[0])
    trees = [Tree(**vars(c)) for c in configs]
    trainer = FakeTrainer(shares_programs=True)
    _ahead(monkeypatch, trainer, SweepSpec(), configs=trees)
    assert [c[0] for c in trainer.calls] == ["cim/0.0"]


@pytest.mark.parametrize("resume, can", [(True, True), (False, False)])
def test_nothing_compiles_ahead_on_resume_or_for_a_trainer_without_it(monkeypatch, resume, can):
    trainer = FakeTrainer(can=can)
    _ahead(monkeypatch, trainer, SweepSpec(resume=resume))
    assert trainer.calls == []


@pytest.mark.parametrize(
    "chunk, num_updates, lengths", [(None, 61, (1,)), (10, 61, (10, 1)), (10, 60, (10,))]
)
def test_chunk_lengths_are_the_chunk_and_the_remainder(chunk, num_updates, lengths):
    spec = SweepSpec(chunk_updates=chunk)
    (run,) = _runs(spec, [types.SimpleNamespace(num_updates=num_updates)])
    assert run.chunk_lengths() == lengths
