"""The task table is the one place task facts live; the trainers' tables agree with it."""

from cimppo_jax import tasks
from cimppo_jax.analysis.aggregate import TASK_BOUNDS
from cimppo_jax.brax.playground import DM_CONTROL_TASKS
from cimppo_jax.brax.presets import PRESETS
from cimppo_jax.gym import envs as gym_envs
from cimppo_jax.gym.presets import PAPER_STEPS, TUNED_STEPS


def test_every_task_has_a_trainer_row_of_its_kind():
    for name, t in tasks.TASKS.items():
        assert t.kind in ("brax", "gym"), name
        if t.kind == "gym":  # any Gymnasium id; gym/envs.py lists only the paper's aliases
            assert gym_envs.is_gym_env(name) and t.tuned_steps and t.paper_steps, name
        else:  # a Brax preset, or a Playground DM Control task (its preset is Playground's)
            assert name in PRESETS or name in DM_CONTROL_TASKS, name


def test_the_derived_tables_read_the_task_rows():
    assert TASK_BOUNDS == {n: t.bounds for n, t in tasks.TASKS.items() if t.bounds}
    assert TASK_BOUNDS["Pendulum-v1"] == (-1200.0, 0.0)
    assert set(PAPER_STEPS) == set(TUNED_STEPS) == set(gym_envs.TASKS)
    assert TUNED_STEPS["BipedalWalker-v3"] == tasks.TASKS["BipedalWalker-v3"].target[1]
    for t in tasks.TASKS.values():
        low, high = t.bounds or (0.0, 1.0)
        assert low < high
        if t.target:
            assert low <= t.target[0] <= high


def test_the_equivalence_margin_is_5_percent_of_the_return_range():
    for name, t in tasks.TASKS.items():
        if t.bounds:
            low, high = t.bounds
            assert t.equivalence_margin == tasks.EQUIVALENCE_SHARE * (high - low), name
    # No bounds: 5% of the balanced episode's 9,360, or no margin at all (nothing equivalent).
    assert tasks.TASKS["inverted_double_pendulum"].equivalence_margin == 0.05 * 9360
    assert tasks.TASKS["ant"].equivalence_margin is None
