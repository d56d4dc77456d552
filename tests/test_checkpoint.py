"""Checkpoints of states with zero-size leaves (what MJX env states hold)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from cimppo_jax.runs import Checkpointer
from cimppo_jax.runs.checkpoint import CheckpointRestoreError


@struct.dataclass
class FakeEnvState:
    q: jax.Array
    act: jax.Array  # zero-size, like mjx's pipeline_state.act of an env with no activations
    contact: dict


def _state(offset: float = 0.0):
    return {
        "env_state": FakeEnvState(
            q=jnp.arange(3.0) + offset,
            act=jnp.zeros((4, 0)),
            contact={"dist": jnp.zeros((0,), jnp.int32), "count": jnp.asarray(7 + int(offset))},
        ),
        "none_field": None,
        "params": np.full((2, 2), 1.5 + offset, np.float32),
    }


def test_a_state_with_zero_size_leaves_saves_and_restores(tmp_path):
    ckpt = Checkpointer(tmp_path / "ckpt")
    ckpt.save(1, _state(), {"note": "first"})
    ckpt.save(2, _state(10.0), {"note": "second"})
    step, restored, meta = ckpt.restore(like=_state(-1.0))
    ckpt.close()
    assert step == 2 and meta == {"note": "second"}
    expected = _state(10.0)
    assert jax.tree.structure(restored) == jax.tree.structure(expected)
    for got, want in zip(jax.tree.leaves(restored), jax.tree.leaves(expected), strict=True):
        assert np.shape(got) == np.shape(want) and np.asarray(got).dtype == np.asarray(want).dtype
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert restored["env_state"].act.shape == (4, 0)
    assert restored["env_state"].contact["dist"].dtype == jnp.int32


@pytest.mark.parametrize(
    "act",
    [jnp.zeros((4, 2)), jnp.zeros((5, 0)), jnp.zeros((4, 0, 1))],
    ids=["not-empty", "other-empty-shape", "other-rank"],
)
def test_a_template_that_disagrees_on_a_zero_size_leaf_does_not_restore(tmp_path, act):
    ckpt = Checkpointer(tmp_path / "ckpt")
    ckpt.save(1, _state(), {})
    like = _state()
    like["env_state"] = like["env_state"].replace(act=act)  # the state of another env
    with pytest.raises(CheckpointRestoreError, match="no checkpoint .* can be restored"):
        ckpt.restore(like=like)
    ckpt.close()


def test_a_zero_size_template_leaf_does_not_restore_a_saved_array(tmp_path):
    ckpt = Checkpointer(tmp_path / "ckpt")
    saved = _state()
    saved["env_state"] = saved["env_state"].replace(act=jnp.asarray([4.0, 0.0]))  # == (4, 0)
    ckpt.save(1, saved, {})
    with pytest.raises(CheckpointRestoreError, match="no checkpoint .* can be restored"):
        ckpt.restore(like=_state())
    ckpt.close()


@pytest.fixture(scope="module", params=[pytest.param("mjx", marks=pytest.mark.slow)])
def mjx_runs(tmp_path_factory):
    pytest.importorskip("mujoco.mjx", reason="mujoco's mjx is not installed")
    from cimppo_jax.brax.runner import BraxBackend, run_brax
    from cimppo_jax.brax.trainer import TrainConfig
    from cimppo_jax.ppo.config import PPOConfig
    from cimppo_jax.ppo.networks import NetworkConfig
    from cimppo_jax.runs import RunOptions, read_rows

    config = TrainConfig(
        env="inverted_pendulum",
        backend="mjx",
        num_envs=4,
        unroll_length=4,
        total_steps=4 * 4 * 2,
        max_episode_steps=20,
        num_eval_episodes=2,
        ppo=PPOConfig(
            num_minibatches=1,
            num_epochs=1,
            network=NetworkConfig(actor_widths=(8,), critic_widths=(8,)),
        ),
    )
    root = tmp_path_factory.mktemp("mjx")
    opts = dict(chunk_updates=1, eval_every=0, progress=False)
    run_brax(config, out_dir=root / "whole", options=RunOptions(**opts))
    run_brax(config, out_dir=root / "split", options=RunOptions(stop_after=1, **opts))
    resumed = run_brax(config, out_dir=root / "split", resume=True, options=RunOptions(**opts))
    init = BraxBackend(config).init_state()
    return (
        init,
        resumed,
        read_rows(root / "whole" / "metrics.csv"),
        read_rows(root / "split" / "metrics.csv"),
    )


def test_an_mjx_state_has_a_zero_size_leaf(mjx_runs):
    init = mjx_runs[0]
    assert any(0 in leaf.shape for leaf in jax.tree.leaves(init.env_state))


def test_an_mjx_run_stopped_after_one_chunk_resumes_to_the_same_rows(mjx_runs):
    _, resumed, whole, split = mjx_runs
    assert resumed.complete and resumed.updates_done == 2
    drop = ("sps", "wall_time")
    assert [{k: v for k, v in r.items() if k not in drop} for r in split] == [
        {k: v for k, v in r.items() if k not in drop} for r in whole
    ]
