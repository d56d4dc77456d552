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


def _qr_operands(jaxpr) -> list[tuple]:
    """The operand shape of every QR factorisation in ``jaxpr``, its sub-programs included."""
    from experiments.bench.flops import sub_jaxprs

    shapes = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "qr":
            shapes.append(tuple(eqn.invars[0].aval.shape))
        for value in eqn.params.values():
            for inner in sub_jaxprs(value):
                shapes.extend(_qr_operands(inner))
    return shapes


def _tiny_learner_init(stacked):
    from cimppo_jax.ppo.agent import make_network
    from cimppo_jax.ppo.config import PPOConfig
    from cimppo_jax.ppo.networks import NetworkConfig
    from cimppo_jax.ppo.update import init_learner

    ppo = PPOConfig(network=NetworkConfig(actor_widths=(8, 8), critic_widths=(8,)))
    network = make_network(ppo, 2)

    def one(key, hp):
        return init_learner(network, ppo, hp, 3, key, num_envs=2, num_updates=3)

    hp = grid_rows(Hyperparams(), [0, 1], {"actor_lr": [1e-3, 3e-4]} if stacked else None)
    return one, hp.hparams, seed_keys(hp.seeds)


@pytest.mark.parametrize("stacked", [False, True])
def test_map_rows_equals_each_row_alone_bit_for_bit(stacked):
    import jax

    from cimppo_jax.ppo.rows import map_rows

    one, hparams, keys = _tiny_learner_init(stacked)
    rows = jax.jit(lambda k, h: map_rows(one, k, h, stacked))(keys, hparams)
    for i in range(len(keys)):
        hp = jax.tree.map(lambda x, i=i: x[i], hparams) if stacked else hparams
        alone = jax.jit(one)(keys[i], hp)
        jax.tree.map(
            lambda r, a, i=i: np.testing.assert_array_equal(np.asarray(r)[i], np.asarray(a)),
            rows,
            alone,
        )
    # the orthogonal layers' QRs have no batch (a vmapped init's would be [rows, n, m])
    qrs = _qr_operands(
        jax.make_jaxpr(lambda k, h: map_rows(one, k, h, stacked))(keys, hparams).jaxpr
    )
    assert qrs and all(len(s) == 2 for s in qrs), qrs


def test_every_runners_init_has_no_batched_qr():
    """The Brax, Gymnasium and envpool inits map their rows (a vmapped one deadlocked)."""
    import jax

    from cimppo_jax.brax.runner import BraxBackend
    from cimppo_jax.brax.trainer import TrainConfig
    from cimppo_jax.gym.trainer import _compiled
    from cimppo_jax.ppo.config import PPOConfig
    from cimppo_jax.ppo.networks import NetworkConfig

    ppo = PPOConfig(num_minibatches=2, network=NetworkConfig((8, 8), (8,)))
    config = TrainConfig(env="inverted_pendulum", num_envs=4, unroll_length=4, ppo=ppo)
    brax = BraxBackend(config.replace(total_steps=16), seeds=[0, 1, 2])
    programs = {"brax": jax.make_jaxpr(brax._init)(brax._keys, brax._hparams)}
    _, _, keys = _tiny_learner_init(stacked=False)
    gym_init = _compiled(ppo, 1, (-1.0,), (1.0,))[4]
    programs["gym"] = jax.make_jaxpr(gym_init, static_argnums=(2, 3, 4))(
        Hyperparams(), keys, 3, 2, 3
    )
    try:
        import envpool  # noqa: F401
    except ImportError:
        pass
    else:
        from cimppo_jax.envpool.trainer import compiled_init

        init = compiled_init(ppo, 1, 3, False)
        programs["envpool"] = jax.make_jaxpr(init, static_argnums=(2, 3))(Hyperparams(), keys, 2, 3)
    for name, closed in programs.items():
        qrs = _qr_operands(closed.jaxpr)
        assert qrs and all(len(s) == 2 for s in qrs), (name, qrs)
