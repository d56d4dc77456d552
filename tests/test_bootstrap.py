"""GAE's bootstrap values from the rollout's own values (cimppo_jax.ppo.bootstrap)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax.ppo.bootstrap import max_truncations, next_values

T, N, OBS = 12, 5, 3


def value_fn(obs):
    return jnp.tanh(obs @ jnp.array([0.3, -1.1, 0.7])) * 4.0 + obs[..., 0] ** 2


def rollout(key, episode_steps, terminate_p):
    """A fake auto-resetting rollout: ``next_obs[t] == obs[t + 1]`` unless an episode ended
    at ``t``; time limits every ``episode_steps`` steps per env, random terminations."""
    k_obs, k_final, k_term, k_start = jax.random.split(key, 4)
    seq = np.array(jax.random.normal(k_obs, (T + 1, N, OBS)))
    final = np.asarray(jax.random.normal(k_final, (T, N, OBS)))
    term_draw = np.asarray(jax.random.uniform(k_term, (T, N))) < terminate_p
    steps = np.array(jax.random.randint(k_start, (N,), 0, episode_steps))  # mid-episode
    terminated, truncated = np.zeros((T, N)), np.zeros((T, N))
    next_obs = seq[1:].copy()
    for t in range(T):
        steps += 1
        cut = steps >= episode_steps
        term = term_draw[t] & ~cut
        truncated[t], terminated[t] = cut, term
        ended = cut | term
        next_obs[t][ended] = final[t][ended]  # the true final obs; obs[t + 1] is a reset one
        steps[ended] = 0
    return jnp.asarray(seq[:-1]), jnp.asarray(next_obs), jnp.asarray(terminated), truncated


@pytest.mark.parametrize("episode_steps", [1, 3, 5, 12, 40])
def test_equals_the_critic_on_every_next_obs_where_it_bootstraps(episode_steps):
    obs, next_obs, terminated, truncated = rollout(
        jax.random.PRNGKey(episode_steps), episode_steps, 0.15
    )
    assert truncated.sum() > 0 or episode_steps > T
    cuts = max_truncations(T, episode_steps)
    got = jax.jit(next_values, static_argnums=(0, 4))(
        value_fn, value_fn(obs), next_obs, jnp.asarray(truncated), cuts
    )
    want = value_fn(next_obs)
    keep = np.asarray(terminated) == 0  # a termination does not bootstrap
    np.testing.assert_allclose(np.asarray(got)[keep], np.asarray(want)[keep], rtol=1e-6, atol=1e-6)


def test_vmapped_over_rows():
    batches = [rollout(jax.random.PRNGKey(k), 4, 0.1) for k in range(3)]
    obs, next_obs, term, trunc = (jnp.stack([b[i] for b in batches]) for i in range(4))
    got = jax.vmap(lambda o, n, tr: next_values(value_fn, value_fn(o), n, tr, 3))(
        obs, next_obs, trunc
    )
    keep = np.asarray(term) == 0
    np.testing.assert_allclose(
        np.asarray(got)[keep], np.asarray(value_fn(next_obs))[keep], rtol=1e-6, atol=1e-6
    )


def test_max_truncations_is_ceil_and_checks_its_input():
    assert [max_truncations(T, m) for m in (1, 3, 5, 12, 13)] == [12, 4, 3, 1, 1]
    with pytest.raises(ValueError, match="episode_steps 0"):
        max_truncations(T, 0)
