"""Env stepping in blocks (cimppo_jax/brax/blocking.py): the same numbers as one vmapped batch."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax.brax.blocking import block_shape, blocked_vmap, default_env_block


@pytest.mark.parametrize(
    ("num_envs", "rows", "outer", "expected"),
    [
        (2048, 512, 1, (512, 4)),
        (2048, 0, 1, (2048, 1)),  # 0: unblocked
        (256, 1024, 16, (64, 4)),  # 16 vmapped seeds count toward a block's rows
        (256, 4096, 16, (256, 1)),
        (100, 64, 1, (50, 2)),  # the largest divisor below the rows
        (13, 4, 1, (1, 13)),  # a prime batch is still split exactly
        (8, 4, 64, (1, 8)),  # more seeds than rows: one env of each seed per call
    ],
)
def test_block_shape(num_envs, rows, outer, expected):
    block, blocks = block_shape(num_envs, rows, outer)
    assert (block, blocks) == expected
    assert block * blocks == num_envs


def _step(state, action):
    # Stands in for an env step: a pytree state, a per-env nonlinearity, an env-local counter.
    pos = jnp.tanh(state["pos"] + 0.1 * action)
    return {"pos": pos, "count": state["count"] + 1, "last": action.sum()}


def _batch(key, n, dim=3):
    k1, k2 = jax.random.split(key)
    state = {"pos": jax.random.normal(k1, (n, dim)), "count": jnp.arange(n)}
    return state, jax.random.normal(k2, (n, dim))


def _assert_trees_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert x.shape == y.shape
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("rows", [0, 1, 4, 16, 64])
def test_blocked_vmap_is_vmap(rows):
    state, action = _batch(jax.random.PRNGKey(0), 16)
    want = jax.vmap(_step)(state, action)
    got = jax.jit(blocked_vmap(_step, rows))(state, action)
    _assert_trees_equal(got, want)


def test_blocked_vmap_under_seed_vmap_and_an_unbatched_argument():
    # Seeds vmapped around the blocked step (as the runner and jax.vmap(train) do); the
    # action is shared by the seeds, so the custom rule sees it unbatched.
    state, action = _batch(jax.random.PRNGKey(1), 16)
    states = jax.tree.map(lambda x: jnp.stack([x, 2 * x, -x]), state)
    want = jax.vmap(jax.vmap(_step), in_axes=(0, None))(states, action)
    got = jax.jit(jax.vmap(blocked_vmap(_step, 12), in_axes=(0, None)))(states, action)
    _assert_trees_equal(got, want)


def test_blocked_vmap_under_two_vmaps():
    state, action = _batch(jax.random.PRNGKey(2), 8)
    states = jax.tree.map(lambda x: jnp.broadcast_to(x, (2, 3, *x.shape)) * 1.5, state)
    actions = jnp.broadcast_to(action, (2, 3, *action.shape))
    want = jax.vmap(jax.vmap(jax.vmap(_step)))(states, actions)
    got = jax.jit(jax.vmap(jax.vmap(blocked_vmap(_step, 6))))(states, actions)
    _assert_trees_equal(got, want)


def test_the_blocks_are_strided_so_a_device_steps_its_own_envs():
    # Block j holds envs j, j + nb, ...: the rows each block call sees, recorded by index.
    seen = []

    def see(v):
        seen.append(np.asarray(v).ravel().tolist())
        return v

    def record(i):  # the callback is handed the whole batch of one physics call
        return jax.pure_callback(
            see, jax.ShapeDtypeStruct(i.shape, i.dtype), i, vmap_method="expand_dims"
        )

    jax.jit(blocked_vmap(record, 4))(jnp.arange(8))
    assert sorted(seen) == [[0, 2, 4, 6], [1, 3, 5, 7]]


def test_default_block_table():
    assert default_env_block("inverted_pendulum", "generalized", "cpu") > 0
    assert default_env_block("inverted_pendulum", "generalized", "gpu") == 0
    assert default_env_block("no_such_env", "generalized", "cpu") > 0  # CPU's default


def test_env_block_is_validated_before_anything_compiles():
    from cimppo_jax.brax.trainer import TrainConfig

    with pytest.raises(ValueError, match=r"invalid env_block -1; valid choices are None"):
        TrainConfig(env_block=-1)
    assert TrainConfig(env_block=0).env_block_rows == 0
    assert TrainConfig(env_block=None).env_block_rows == default_env_block(
        "inverted_pendulum", "generalized"
    )


@pytest.mark.slow
def test_blocked_training_equals_the_unblocked_program():
    """Same keys, same rows: 2 grid points x 2 seeds of 16 envs trained blocked (8 rows per
    physics call, so 2 envs of each row per call) and unblocked give the same numbers."""
    from test_brax_runner import tiny_config

    from cimppo_jax.brax.runner import BraxBackend

    grid = {"alpha": [0.5, 2.0]}
    out, loops = {}, {}
    for rows in (0, 8):
        backend = BraxBackend(tiny_config().replace(env_block=rows), [0, 1], grid=grid)
        state = backend.init_state()
        init_obs = np.asarray(state.env_state.obs)
        loops[rows] = backend._chunk_of(2).lower(state, backend._hparams).as_text().count("while")
        state, metrics = backend.advance(state, 2)
        evals = backend.evaluate(state, 2)
        out[rows] = (init_obs, np.asarray(state.env_state.obs), metrics, evals)
    assert loops[8] > loops[0]  # the blocked program loops over its blocks
    (obs0_a, obs_a, m_a, e_a), (obs0_b, obs_b, m_b, e_b) = out[0], out[8]
    assert obs0_a.shape == (4, 16, 4)  # rows x envs x obs
    np.testing.assert_allclose(obs0_b, obs0_a, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(obs_b, obs_a, rtol=1e-4, atol=1e-4)
    for name in ("policy_loss", "value_loss", "approx_kl", "episode_return", "entropy"):
        np.testing.assert_allclose(m_b[name], m_a[name], rtol=1e-3, atol=1e-5, err_msg=name)
    for name in e_a:
        np.testing.assert_allclose(e_b[name], e_a[name], rtol=1e-3, err_msg=name)
