"""The rows of a run (cimppo_jax/ppo/rows.py), one helper for both runners."""

import numpy as np
import pytest

from cimppo_jax.ppo.config import Hyperparams
from cimppo_jax.ppo.rows import grid_rows, seed_keys


def test_grid_rows_are_point_major_with_a_column_per_swept_field():
    rows = grid_rows(Hyperparams(), [3, 5], {"alpha": [0.5, 2.0], "gamma": [0.9]})
    assert rows.points == [{"alpha": 0.5, "gamma": 0.9}, {"alpha": 2.0, "gamma": 0.9}]
    assert rows.seeds == [3, 5, 3, 5] and rows.stacked
    np.testing.assert_array_equal(rows.columns["alpha"], [0.5, 0.5, 2.0, 2.0])
    np.testing.assert_allclose(np.asarray(rows.hparams.penalty.alpha), [0.5, 0.5, 2.0, 2.0])
    np.testing.assert_allclose(np.asarray(rows.hparams.gamma), [0.9] * 4)


def test_without_a_grid_the_rows_are_the_seeds():
    hp = Hyperparams()
    rows = grid_rows(hp, (1, 2))
    assert rows.points == [{}] and rows.seeds == [1, 2] and rows.columns == {}
    assert rows.hparams is hp and not rows.stacked
    with pytest.raises(ValueError, match="need at least one seed"):
        grid_rows(hp, [])
    with pytest.raises(ValueError, match="invalid grid field 'alpah'"):
        grid_rows(hp, [0], {"alpah": [1.0]})


def test_both_runners_use_the_same_rows_helpers():
    from cimppo_jax.brax import runner as brax_runner
    from cimppo_jax.gym import runner as gym_runner
    from cimppo_jax.gym import trainer as gym_trainer
    from cimppo_jax.ppo import rows

    assert brax_runner.seed_keys is gym_trainer.seed_keys is rows.seed_keys
    assert brax_runner.default_ids is gym_runner.default_ids is rows.default_ids
    assert brax_runner.GUARDED_METRICS is gym_runner.GUARDED_METRICS
    assert seed_keys([0, 7]).shape == (2, 2)
