"""A hyper-parameter grid x seeds as one compiled program (ppo/grid.py, BraxBackend(grid=...))."""

from __future__ import annotations

import chex
import jax
import numpy as np
import pytest

from cimppo_jax import PenaltyConfig
from cimppo_jax.brax.runner import BraxBackend, run_brax
from cimppo_jax.brax.trainer import TrainConfig
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.grid import grid_points, stack_hparams
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.runs import RunOptions, read_rows

CONFIG = TrainConfig(
    env="inverted_pendulum",
    num_envs=16,
    unroll_length=8,
    total_steps=16 * 8 * 3,
    max_episode_steps=50,
    num_eval_episodes=2,
    ppo=PPOConfig(
        num_minibatches=2,
        num_epochs=2,
        network=NetworkConfig(actor_widths=(16,), critic_widths=(16,)),
    ),
    hparams=Hyperparams(
        gamma=0.97, actor_lr=1e-3, critic_lr=1e-3, penalty=PenaltyConfig(kernel="gaussian")
    ),
)
ALPHAS = [0.1, 1.0, 10.0]


def test_grid_points_and_stacking():
    points = grid_points({"alpha": [1, 2], "actor_lr": [1e-3, 1e-4, 1e-5]})
    assert len(points) == 6 and points[1] == {"alpha": 1.0, "actor_lr": 1e-4}
    stacked = stack_hparams(CONFIG.hparams, points)
    np.testing.assert_allclose(stacked.penalty.alpha, [1, 1, 1, 2, 2, 2])
    np.testing.assert_allclose(stacked.gamma, [0.97] * 6)
    assert stacked.penalty.kernel == "gaussian"  # static fields untouched
    with pytest.raises(ValueError, match=r"invalid grid field 'alfa'; valid choices are \["):
        grid_points({"alfa": [1.0]})
    with pytest.raises(ValueError, match="alpha must be >= 0"):
        stack_hparams(CONFIG.hparams, grid_points({"alpha": [-1.0]}))


@pytest.mark.slow  # four Brax programs; the Gymnasium grid checks the same in the default run
def test_a_three_point_grid_compiles_once_and_matches_separate_runs():
    grid = BraxBackend(CONFIG, [0, 1], grid={"alpha": ALPHAS})
    assert grid.seeds == [0, 1] * 3
    np.testing.assert_allclose(grid.grid_columns["alpha"], [0.1, 0.1, 1, 1, 10, 10])
    state, metrics = grid.advance(grid.init_state(), 3)
    assert grid._chunk_of(3)._cache_size() == 1  # one program for all points and seeds
    np.testing.assert_allclose(metrics["alpha"][:, 0], grid.grid_columns["alpha"])
    for i, alpha in enumerate(ALPHAS):
        pen = CONFIG.hparams.penalty.replace(alpha=alpha)
        alone = BraxBackend(CONFIG.replace(hparams=CONFIG.hparams.replace(penalty=pen)), [0, 1])
        one, m = alone.advance(alone.init_state(), 3)
        rows = jax.tree.map(lambda x, i=i: x[2 * i : 2 * i + 2], state.learner.params)
        chex.assert_trees_all_close(rows, one.learner.params, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(
            metrics["policy_loss"][2 * i : 2 * i + 2], m["policy_loss"], rtol=1e-4, atol=1e-6
        )
    # The points differ (alpha does act on CIM) and the seeds differ.
    losses = metrics["cim"][:, -1]
    assert len(set(np.round(losses, 8))) > 1


@pytest.mark.slow
def test_a_grid_run_writes_a_column_per_swept_field(tmp_path):
    # The same rows (3 points x seeds 0, 1) and chunk as above: the compiled program is reused.
    run_brax(
        CONFIG,
        [0, 1],
        out_dir=tmp_path,
        grid={"alpha": ALPHAS},
        options=RunOptions(chunk_updates=3, progress=False),
    )
    rows = read_rows(tmp_path / "metrics.csv")
    assert [float(r["alpha"]) for r in rows if r["update"] == "3"] == [
        a for a in ALPHAS for _ in (0, 1)
    ]
