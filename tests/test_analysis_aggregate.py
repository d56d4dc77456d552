"""The claim across tasks (:mod:`cimppo_jax.analysis.aggregate`) on scores whose answer is known."""

import json

import numpy as np
import pytest
from rliable import metrics

from cimppo_jax.analysis import aggregate, stats


def _cell(env, penalty, values, kernel="biweight"):
    # A summary entry as summarize writes it (no task comparison: own last evaluations).
    return {
        "env": env,
        "penalty": penalty,
        "kernel": kernel,
        "seeds": list(range(len(values))),
        "final_return_per_seed": list(values),
    }


def _summary():
    # Normalised: clip and kl 0.5 on every seed; cim 0.6, 0.7, 0.8, 0.9, 1.0 on both tasks
    # (5 seeds: aggregate.MIN_RUNS).
    cim = np.array([0.6, 0.7, 0.8, 0.9, 1.0])
    return [
        _cell("Pendulum-v1", "clip", [-600.0] * 5),
        _cell("Pendulum-v1", "kl", [-600.0] * 5),
        _cell("Pendulum-v1", "cim", list(-1200 + 1200 * cim), kernel="triangular"),
        _cell("BipedalWalker-v3", "clip", [100.0] * 5),
        _cell("BipedalWalker-v3", "kl", [100.0] * 5),
        _cell("BipedalWalker-v3", "cim", list(-100 + 400 * cim)),
    ]


def test_iqm_and_probability_of_improvement_of_known_scores():
    claim = aggregate.aggregate_claim(_summary(), reps=500)
    assert claim["tasks"] == ["Pendulum-v1", "BipedalWalker-v3"] and not claim["tasks_left_out"]
    assert claim["normalisation"]["Pendulum-v1"] == {
        "random": -1200.0,
        "max": 0.0,
        "source": aggregate.TABLE,
    }
    assert claim["kernels"]["Pendulum-v1"]["cim"] == "triangular"
    iqm = claim["iqm"]
    # cim's 10 pooled scores 0.6 .. 1.0 (each twice): the middle six 0.7, 0.7, ..., 0.9.
    assert iqm["cim"]["estimate"] == pytest.approx(0.8)
    assert iqm["clip"] == {"estimate": pytest.approx(0.5), "ci95": pytest.approx([0.5, 0.5])}
    lo, hi = iqm["cim"]["ci95"]
    assert 0.6 <= lo < 0.8 < hi <= 1.0
    poi = claim["probability_of_improvement"]
    assert list(poi) == ["cim>clip", "cim>kl", "clip>kl"]  # the paper's order first
    assert poi["cim>clip"]["estimate"] == 1.0 and poi["cim>clip"]["ci95"] == [1.0, 1.0]
    assert poi["cim>clip"]["decided"] and poi["cim>clip"]["direction"] == "cim > clip"
    assert poi["clip>kl"]["estimate"] == 0.5 and not poi["clip>kl"]["decided"]
    assert "P(clip > kl) 0.50 [0.50, 0.50] (not decided)" in claim["sentence"]
    assert "P(cim > clip) 1.00 [1.00, 1.00] (decided, cim > clip)" in claim["sentence"]
    json.dumps(claim, allow_nan=False)  # strict JSON as it is


def test_the_estimators_are_rliables():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(5, 3)), rng.normal(0.3, 1.0, size=(5, 3))
    y[:, 0] = x[:, 0]  # an exact tie on one task counts 0.5
    x[0, 1] = y[0, 1]  # and a tied pair of runs half
    ours = aggregate.probability_of_improvement(list(x.T), list(y.T))
    assert ours == pytest.approx(metrics.probability_of_improvement(x, y))
    claim = aggregate.aggregate_claim(
        [_cell(f"T{t}", p, v[:, t]) for t in range(3) for p, v in (("clip", x), ("kl", y))],
        bounds={f"T{t}": (0.0, 1.0) for t in range(3)},  # identity normalisation
        reps=200,
    )
    assert claim["iqm"]["clip"]["estimate"] == pytest.approx(metrics.aggregate_iqm(x))
    assert claim["probability_of_improvement"]["clip>kl"]["estimate"] == pytest.approx(ours)


def test_a_task_without_bounds_uses_its_observed_range_and_says_so():
    summary = [_cell("MyTask", "clip", [10.0, 20.0]), _cell("MyTask", "kl", [0.0, 30.0])]
    claim = aggregate.aggregate_claim(summary, reps=100)
    assert claim["normalisation"]["MyTask"] == {
        "random": 0.0,
        "max": 30.0,
        "source": aggregate.OBSERVED,
    }
    assert "normalised by the runs' observed min/max: MyTask" in claim["sentence"]
    assert aggregate.normalise([5.0, 5.0], 5.0, 5.0).tolist() == [0.0, 0.0]


def test_tasks_missing_a_penalty_are_left_out_by_name():
    summary = [*_summary(), _cell("LunarLanderContinuous-v3", "clip", [200.0, 250.0])]
    claim = aggregate.aggregate_claim(summary, reps=100)
    assert "LunarLanderContinuous-v3" not in claim["tasks"]
    assert claim["tasks_left_out"] == {
        "LunarLanderContinuous-v3": "no evaluated runs of ['cim', 'kl']"
    }
    assert claim["sentence"].endswith("; left out: LunarLanderContinuous-v3.")
    assert aggregate.aggregate_claim([_cell("Pendulum-v1", "clip", [1.0])]) is None


def test_too_few_seeds_decide_nothing_across_tasks():
    # cim beats clip on both seeds of one task: the bootstrap interval collapses to [1, 1],
    # the per-task paired t interval (1 degree of freedom) contains 0. Neither decides.
    summary = [
        _cell("Pendulum-v1", "clip", [-600.0, -500.0]),
        _cell("Pendulum-v1", "cim", [-400.0, -200.0]),
    ]
    claim = aggregate.aggregate_claim(summary, reps=200)
    poi = claim["probability_of_improvement"]["cim>clip"]
    assert poi["ci95"] == [1.0, 1.0]
    assert not poi["decided"] and poi["direction"] is None
    assert poi["reason"] == "too few seeds: 2" and claim["min_runs"] == aggregate.MIN_RUNS
    assert "P(cim > clip) 1.00 [1.00, 1.00] not decided (too few seeds: 2)" in claim["sentence"]
    per_task = stats.difference({0: -400.0, 1: -200.0}, {0: -600.0, 1: -500.0})
    assert per_task["method"] == stats.PAIRED and not per_task["decided"]
    # The same separation at MIN_RUNS seeds on each task is decided; one task short of it
    # (4 seeds of clip) makes the pair undecided again, naming the smallest count.
    five = [
        _cell("Pendulum-v1", "clip", [-600.0, -550.0, -500.0, -450.0, -400.0]),
        _cell("Pendulum-v1", "cim", [-300.0, -250.0, -200.0, -150.0, -100.0]),
    ]
    decided = aggregate.aggregate_claim(five, reps=200)["probability_of_improvement"]["cim>clip"]
    assert decided["decided"] and decided["direction"] == "cim > clip"
    short = [
        *five,
        _cell("BipedalWalker-v3", "clip", [0.0] * 4),
        _cell("BipedalWalker-v3", "cim", [200.0] * 5),
    ]
    short_poi = aggregate.aggregate_claim(short, reps=200)["probability_of_improvement"]
    assert short_poi["cim>clip"]["reason"] == "too few seeds: 4"
    assert not short_poi["cim>clip"]["decided"]
    with pytest.raises(ValueError, match="min_runs must be an int >= 2, got 1"):
        aggregate.aggregate_claim(five, min_runs=1)


def test_probabilities_of_improvement_are_decided_at_the_bonferroni_level():
    # Overlapping scores: a pair is decided by its interval at 1 - 0.05/3, which always
    # holds the 95% one; a pair whose 95% interval excludes 0.5 may still be undecided.
    rng = np.random.default_rng(3)
    summary = [
        _cell("Pendulum-v1", pen, list(-300 + shift + rng.normal(0, 60, size=10)))
        for pen, shift in (("cim", 0.0), ("clip", -60.0), ("kl", -1000.0))
    ]
    claim = aggregate.aggregate_claim(summary, reps=2000)
    poi = claim["probability_of_improvement"]
    for v in poi.values():
        assert v["ci_family"][0] <= v["ci95"][0] and v["ci95"][1] <= v["ci_family"][1]
        assert v["reason"].endswith("(Bonferroni over 3 pairs)")
        assert v["decided"] == (v["ci_family"][0] > 0.5 or v["ci_family"][1] < 0.5)
    assert poi["cim>kl"]["decided"] and "Bonferroni over 3 pairs" in claim["method"]
