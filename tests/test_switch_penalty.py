"""The switched penalty: several penalties in one program, the member a traced index."""

from __future__ import annotations

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax import PenaltyConfig, get_penalty, policy_loss
from cimppo_jax.penalties.switch import member_name, switched_name
from cimppo_jax.ppo.config import Hyperparams
from cimppo_jax.ppo.update import make_update
from tests.test_update import PPO, batch, learner_for, run_update

MEMBERS = ("clip", "kl", "cim")
NAME = switched_name(MEMBERS)


def member_config(name, **static):
    # The members' own traced constants differ from the defaults, so a switch that read
    # another member's would show.
    return PenaltyConfig(
        penalty=name, epsilon=0.15, d_targ=0.02, alpha=0.7, init_beta=0.3, **static
    )


def switched(index, **static):
    return member_config(NAME, **static).replace(member=float(index))


def sample_terms(key, b=32, d=2):
    k = jax.random.split(key, 6)
    mean_old = jax.random.normal(k[0], (b, d))
    std_old = jnp.exp(0.2 * jax.random.normal(k[1], (b, d)))
    mean_new = mean_old + 0.3 * jax.random.normal(k[2], (b, d))
    std_new = std_old * jnp.exp(0.2 * jax.random.normal(k[3], (b, d)))
    lp_old = jax.random.normal(k[4], (b,))
    lp_new = lp_old + 0.2 * jax.random.normal(k[5], (b,))
    adv = jax.random.normal(jax.random.fold_in(key, 9), (b,))
    return lp_new, lp_old, adv, mean_old, std_old, mean_new, std_new


def _loss(config, mean_new, args):
    a = list(args)
    a[5] = mean_new
    return policy_loss(config, *a, beta=jnp.float32(0.4))


#: One compiled loss and gradient for every member of the switched penalty.
SWITCHED_LOSS = jax.jit(jax.value_and_grad(_loss, argnums=1, has_aux=True))


@pytest.mark.parametrize("index", range(len(MEMBERS)))
def test_each_member_computes_its_own_loss_and_gradient(index):
    args = sample_terms(jax.random.PRNGKey(index))
    own = member_config(MEMBERS[index])
    (l_own, d_own), g_own = jax.value_and_grad(_loss, argnums=1, has_aux=True)(own, args[5], args)
    (l_mix, d_mix), g_mix = SWITCHED_LOSS(switched(index), args[5], args)
    np.testing.assert_allclose(l_mix, l_own, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(g_mix, g_own, rtol=1e-5, atol=1e-7)
    for key in ("approx_kl", "clip_fraction", "kl", "beta"):
        np.testing.assert_allclose(d_mix[key], d_own[key], rtol=1e-6)


def test_the_members_differ_so_the_switch_is_seen():
    args = sample_terms(jax.random.PRNGKey(3))
    losses = [float(policy_loss(switched(i), *args, beta=jnp.float32(0.4))[0]) for i in range(3)]
    assert len(set(losses)) == 3


@functools.cache
def switched_update():
    """One jitted update for every member: the members differ in a traced number only."""
    network, _ = learner_for(PPO, Hyperparams(penalty=switched(0)))
    return jax.jit(make_update(network, PPO))


def run_switched(index, data):
    hparams = Hyperparams(penalty=switched(index))
    _, learner = learner_for(PPO, hparams)
    return switched_update()(learner, data, hparams)


@pytest.mark.parametrize("index", range(len(MEMBERS)))
def test_an_update_equals_the_members_own(index):
    """One whole update (epochs, adaptation, initial coefficient) of the switched config
    trains what the member's own config trains; the member shares every static field,
    and every member runs the one compiled program."""
    data = batch(jax.random.PRNGKey(7))
    l_own, m_own = run_update(PPO, Hyperparams(penalty=member_config(MEMBERS[index])), data)
    l_mix, m_mix = run_switched(index, data)
    chex.assert_trees_all_close(l_mix.params, l_own.params, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(l_mix.beta, l_own.beta, rtol=1e-6)
    for key in m_own:
        np.testing.assert_allclose(m_mix[key], m_own[key], rtol=1e-4, atol=1e-6, err_msg=key)
    # KL-PPO's beta moves (the update's KL is off its target); the others keep theirs.
    assert (float(l_mix.beta) != np.float32(0.3)) == (MEMBERS[index] == "kl")
    assert switched_update()._cache_size() == 1


def test_vmapped_over_the_member_each_row_is_its_own():
    """Under ``vmap`` over ``member`` (a grid of penalties) every branch runs and each row
    selects its own: the rows equal the unbatched switch."""
    data = batch(jax.random.PRNGKey(8))
    rows = [run_switched(i, data)[0] for i in range(3)]
    hp = [Hyperparams(penalty=switched(i)) for i in range(3)]
    stacked = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *hp)
    network, _ = learner_for(PPO, hp[0])
    learners = jax.vmap(lambda h: learner_for(PPO, h)[1])(stacked)
    out, _ = jax.jit(jax.vmap(make_update(network, PPO), in_axes=(0, None, 0)))(
        learners, data, stacked
    )
    for i, row in enumerate(rows):
        got = jax.tree.map(lambda x, i=i: x[i], out.params)
        chex.assert_trees_all_close(got, row.params, rtol=1e-5, atol=1e-6)


def test_initial_coefficient_is_the_members():
    adaptive = switched_name(("clip", "cim_adaptive"))
    config = PenaltyConfig(penalty=adaptive, member=1.0)
    want = get_penalty("cim_adaptive").initial_coef(PenaltyConfig(penalty="cim_adaptive"), 3)
    assert float(get_penalty(adaptive).initial_coef(config, 3)) == pytest.approx(want)
    assert float(get_penalty(adaptive).initial_coef(config.replace(member=0.0), 3)) == 0.5


def test_member_name_and_hint():
    assert member_name(switched(2)) == "cim"
    assert member_name(PenaltyConfig(penalty="kl")) == "kl"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(penalty="clip+nope"), r"invalid penalty 'nope' in 'clip\+nope'; valid choices"),
        (dict(penalty="clip+kl", member=2.0), r"member of 'clip\+kl' must be an index 0..1"),
        (dict(penalty="clip+kl", member=0.5), r"must be an index 0..1, got 0.5"),
        (dict(penalty="clip+clip"), r"two or more distinct members"),
    ],
)
def test_bad_switched_configs_are_one_line_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PenaltyConfig(**kwargs)


def test_members_adapting_on_different_statistics_are_refused():
    with pytest.raises(ValueError, match="adapt on different statistics"):
        PenaltyConfig(penalty="kl+cim_adaptive")


def test_member_is_no_sweep_flag_nor_grid_axis():
    from cimppo_jax.ppo.grid import grid_names

    assert "member" not in grid_names()


@pytest.fixture
def mean_shift_penalty():
    """A toy penalty with a diagnostic of its own, registered for one test."""
    from cimppo_jax.penalties import Penalty, register_penalty, unregister_penalty

    def shift(terms):
        return jnp.mean(jnp.sum((terms.mean_new - terms.mean_old) ** 2, axis=-1))

    def objective(config, terms):
        return jnp.mean(terms.ratio * terms.advantages) - config.alpha * shift(terms)

    register_penalty(
        Penalty(
            "shift_toy",
            objective,
            fields=("alpha",),
            diagnostics=lambda c, t: {"mean_shift": shift(t)},
        )
    )
    yield "shift_toy"
    unregister_penalty("shift_toy")


def test_a_members_own_diagnostics_are_logged_and_nan_for_the_others(mean_shift_penalty):
    """A registered penalty's extra diagnostics reach the switched loss: its own values
    for its rows, NaN for the other members' rows (a column every row has)."""
    name = switched_name(("clip", mean_shift_penalty))
    args = sample_terms(jax.random.PRNGKey(5))
    loss = jax.jit(lambda c: policy_loss(c, *args, beta=jnp.float32(0.4)))
    _, own = policy_loss(PenaltyConfig(penalty=mean_shift_penalty), *args, beta=jnp.float32(0.4))
    _, mine = loss(PenaltyConfig(penalty=name, member=1.0))
    _, clip = loss(PenaltyConfig(penalty=name, member=0.0))
    np.testing.assert_allclose(mine["mean_shift"], own["mean_shift"], rtol=1e-6)
    assert np.isnan(clip["mean_shift"])
