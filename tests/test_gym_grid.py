"""A hyper-parameter grid x seeds on the Gymnasium adapter (GymTrainer/run_gym(grid=...))."""

from __future__ import annotations

import chex
import jax
import numpy as np
import pytest
from test_gym_runner import CONFIG as RUNNER_CONFIG

from cimppo_jax.gym.runner import GymBackend, run_gym
from cimppo_jax.gym.trainer import GymTrainer
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.runs import RunOptions, read_rows

# KL-PPO, swept over init_beta (which enters through the init): its dynamics are smooth, so
# a point's rows match a separate run closely. (CIM's sqrt(kappa(0) - V) has an unbounded
# slope near equal policies, which turns the float rounding of another vmap width into
# visible differences after a few updates.) normalize_reward: gamma enters there too.
CONFIG = RUNNER_CONFIG.replace(  # test_gym_runner's static settings, 3 updates, KL-PPO
    total_steps=3 * 64,
    hparams=RUNNER_CONFIG.hparams.replace(penalty=PenaltyConfig(penalty="kl")),
)
SEEDS = [0, 1]
BETAS = [0.3, 1.0, 3.0]
UPDATES = 3
OPTIONS = RunOptions(chunk_updates=1, progress=False)


def with_beta(beta):
    pen = CONFIG.hparams.penalty.replace(init_beta=beta)
    return CONFIG.replace(hparams=CONFIG.hparams.replace(penalty=pen))


def train(trainer, updates=UPDATES):
    state, history = trainer.init_state(), []
    for _ in range(updates):
        state, metrics = trainer.train_step(state)
        history.append(metrics)
    trainer.close()
    return state, {k: np.stack([m[k] for m in history], axis=1) for k in history[0]}


@pytest.fixture(scope="module")
def grid_run():
    trainer = GymTrainer(CONFIG, SEEDS, grid={"init_beta": BETAS})
    # The compiled functions are shared by every trainer of these static settings (other
    # test files in this process may have compiled them for other shapes): count new ones.
    before = trainer._update._cache_size(), trainer._init._cache_size()
    state, metrics = train(trainer)
    trainer.compiled_here = (
        trainer._update._cache_size() - before[0],
        trainer._init._cache_size() - before[1],
    )
    return trainer, state, metrics


def test_a_three_point_grid_is_one_program_of_point_major_rows(grid_run):
    trainer, state, metrics = grid_run
    assert trainer.seeds == SEEDS * 3
    assert trainer.points == [{"init_beta": b} for b in BETAS]
    np.testing.assert_allclose(trainer.grid_columns["init_beta"], [0.3, 0.3, 1, 1, 3, 3])
    np.testing.assert_allclose(
        metrics["init_beta"], np.repeat(trainer.grid_columns["init_beta"][:, None], 3, 1)
    )
    # At most one compiled update (and init) for every point and seed, over all the updates.
    assert trainer.compiled_here[0] <= 1 and trainer.compiled_here[1] <= 1
    assert trainer._update._cache_size() >= 1
    assert jax.tree.leaves(state.learner.params)[0].shape[0] == 6
    # The points differ (beta weighs the KL penalty): the rows of one seed are not all the same.
    assert len(set(np.round(metrics["policy_loss"][::2, -1], 8))) == 3


@pytest.mark.parametrize("i", range(len(BETAS)))
def test_each_points_rows_equal_a_separate_run(grid_run, i):
    _, state, metrics = grid_run
    alone_state, alone = train(GymTrainer(with_beta(BETAS[i]), SEEDS))
    rows = slice(2 * i, 2 * i + 2)
    mine = jax.tree.map(lambda x: x[rows], state.learner.params)
    chex.assert_trees_all_close(mine, alone_state.learner.params, rtol=1e-5, atol=1e-6)
    for name in (
        "policy_loss",
        "value_loss",
        "approx_kl",
        "beta",
        "kl_after_update",
        "episode_return",
        "step",
    ):
        np.testing.assert_allclose(metrics[name][rows], alone[name], rtol=1e-5, atol=1e-6)


def test_run_gym_writes_the_swept_column_and_refuses_another_grid(tmp_path):
    # The same rows (3 points x 2 seeds) as the fixture: the compiled programs are reused.
    run_gym(
        CONFIG,
        SEEDS,
        out_dir=tmp_path,
        grid={"init_beta": BETAS},
        options=RunOptions(chunk_updates=1, progress=False, stop_after=2),
    )
    rows = read_rows(tmp_path / "metrics.csv")
    assert [(int(r["seed"]), float(r["init_beta"])) for r in rows if r["update"] == "2"] == [
        (s, a) for a in BETAS for s in SEEDS
    ]
    with pytest.raises(ValueError, match=r"cannot resume .*grid"):
        run_gym(
            CONFIG,
            SEEDS,
            out_dir=tmp_path,
            grid={"init_beta": [0.3, 1.0, 5.0]},
            resume=True,
            options=OPTIONS,
        )
    result = run_gym(
        CONFIG, SEEDS, out_dir=tmp_path, grid={"init_beta": BETAS}, resume=True, options=OPTIONS
    )
    assert result.complete
    rows = read_rows(tmp_path / "metrics.csv")
    got = sorted((int(r["update"]), float(r["init_beta"]), int(r["seed"])) for r in rows)
    assert got == sorted((u, a, s) for u in (1, 2, 3) for a in BETAS for s in SEEDS)


@pytest.mark.parametrize(
    "grid, message",
    [
        ({"alfa": [1.0]}, r"invalid grid field 'alfa'; valid choices are \[.*'alpha'"),
        ({"alpha": [-1.0]}, r"alpha must be >= 0"),
        ({"alpha": []}, r"grid field 'alpha' needs a non-empty list"),
    ],
)
def test_a_bad_grid_is_a_one_line_error_before_anything_is_written(tmp_path, grid, message):
    out = tmp_path / "run"
    with pytest.raises(ValueError, match=message) as info:
        run_gym(CONFIG, SEEDS, out_dir=out, grid=grid, options=OPTIONS)
    assert "\n" not in str(info.value)
    assert not out.exists()
    with pytest.raises(ValueError, match=message):
        GymBackend(CONFIG, SEEDS, grid=grid)


def test_no_grid_keeps_the_meta_and_rows_of_before():
    backend = GymBackend(CONFIG, SEEDS)
    assert "grid" not in backend.meta and backend.seeds == SEEDS
    assert backend.trainer.grid_columns == {}
