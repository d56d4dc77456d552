"""The fused Brax trainer: learning, seeds, truncation, config errors (runner: test_brax_runner)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cimppo_jax import PenaltyConfig
from cimppo_jax.brax.trainer import (
    TrainConfig,
    init_train_state,
    make_env,
    make_rollout,
    train,
)
from cimppo_jax.compat import training_jit
from cimppo_jax.ppo.agent import apply_agent, make_network
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig

SMALL_NET = NetworkConfig(actor_widths=(32, 32), critic_widths=(32, 32))
SMALL_PPO = PPOConfig(num_minibatches=4, num_epochs=4, network=SMALL_NET)


def small_config(penalty="clip", **kw):
    base = dict(
        env="inverted_pendulum",
        num_envs=128,
        unroll_length=16,
        total_steps=128 * 16 * 30,
        max_episode_steps=200,
        num_eval_episodes=8,
        ppo=SMALL_PPO,
        hparams=Hyperparams(
            gamma=0.97, actor_lr=1e-3, critic_lr=1e-3, penalty=PenaltyConfig(penalty=penalty)
        ),
    )
    base.update(kw)
    return TrainConfig(**base)


# CIM (the project's subject) in the default run; Clip and KL in the end-to-end group.
@pytest.fixture(
    scope="module",
    params=[
        "cim",
        pytest.param("clip", marks=pytest.mark.slow),
        pytest.param("kl", marks=pytest.mark.slow),
    ],
)
def trained(request):
    """Seeds [0, 1, 0] of each penalty trained in one vmapped, jitted program."""
    config = small_config(request.param, total_steps=128 * 16 * 50)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in (0, 1, 0)])
    state, metrics = training_jit(jax.vmap(train, in_axes=(None, 0)))(config, keys)
    return request.param, config, state, jax.tree.map(np.asarray, metrics)


def test_each_penalty_learns_inverted_pendulum(trained):
    penalty, config, _, metrics = trained
    returns = metrics["episode_return"]  # [seeds, updates], NaN where no episode ended
    first = np.nanmean(returns[:, :3])
    last = np.nanmean(returns[:, -5:], axis=1)
    # A random policy balances the pole for about 5 steps; 40 is out of its reach. (CIM
    # with the paper's alpha = 1 learns slowest: it ends near 60-70 here, clip and kl > 150.)
    assert first < 15, (penalty, first)
    assert np.all(last > 40), (penalty, last)
    assert metrics["step"][0, -1] == config.num_updates * config.steps_per_update


def test_vmapped_seeds_differ_and_repeat(trained):
    _, _, state, metrics = trained
    np.testing.assert_array_equal(metrics["policy_loss"][0], metrics["policy_loss"][2])
    assert not np.array_equal(metrics["policy_loss"][0], metrics["policy_loss"][1])
    leaves = jax.tree.leaves(state.learner.params)
    assert all(np.array_equal(x[0], x[2]) for x in leaves)
    assert any(not np.array_equal(x[0], x[1]) for x in leaves)


def test_penalty_diagnostics_are_logged(trained):
    penalty, _, _, metrics = trained
    for name in (
        "approx_kl",
        "clip_fraction",
        "kl",
        "cim",
        "beta",
        "kl_asymmetry",
        "theorem1_term",
        "explained_variance",
        "entropy",
        "value_loss",
    ):
        assert np.all(np.isfinite(metrics[name])), name
    if penalty == "kl":
        assert np.any(metrics["beta"] != 0.5)  # Algorithm 1 adapted beta
        assert np.all(np.isfinite(metrics["kl_after_update"]))
    else:
        assert np.all(metrics["beta"] == 0.5)
    # Once the pole stays up until the time limit the returns are nearly constant and the
    # explained variance drops to ~0, so look at its best value: an untrained critic sits
    # at or below 0.
    assert np.all(np.nanmax(metrics["explained_variance"], axis=1) > 0.3)


def test_truncation_keeps_the_true_final_observation():
    # Episodes of 3 steps: step 3 is a time limit, its next_obs the state after the
    # third action, and the following obs the reset state.
    config = small_config(num_envs=4, unroll_length=8, max_episode_steps=3, total_steps=4 * 8)
    state = jax.jit(init_train_state)(config, jax.random.PRNGKey(3))  # eager: 20 s
    env = make_env(config.env, config.backend, config.episode_length, config.action_repeat)
    first_obs = state.env_state.obs
    _, batch, _ = jax.jit(make_rollout(config))(state)
    term, trunc = np.asarray(batch.terminated), np.asarray(batch.truncated)
    assert np.all(term + trunc <= 1)
    # The bootstrap values the rollout hands the update: V of every true next observation
    # where the episode did not terminate, from its own values and a pass over the cut ones.
    network = make_network(config.ppo, env.action_size)
    _, _, want = apply_agent(
        network, state.learner.params, batch.next_obs, config.ppo.normalize_obs
    )
    keep = term == 0
    assert trunc[keep].sum() > 0
    np.testing.assert_allclose(
        np.asarray(batch.next_value)[keep], np.asarray(want)[keep], rtol=1e-5, atol=1e-5
    )
    # Replay the same actions by hand, without auto-reset.
    s = state.env_state
    step = jax.jit(env.env.step)  # EpisodeWrapper only; op by op it takes a minute
    for t in range(3):
        s = step(s, jnp.clip(batch.action[t], -1.0, 1.0))
        running = term[:t].sum(axis=0) == 0  # the replay is valid until a pole falls
        np.testing.assert_allclose(batch.next_obs[t][running], s.obs[running], atol=1e-5)
    alive = term[:3].sum(axis=0) == 0  # envs whose pole did not fall in 3 steps
    assert alive.any()
    np.testing.assert_array_equal(trunc[2][alive], 1.0)
    np.testing.assert_array_equal(trunc[:2][:, alive], 0.0)
    # After the time limit the env restarts from its first state.
    np.testing.assert_allclose(batch.obs[3][alive], first_obs[alive], atol=1e-6)
    assert not np.allclose(batch.next_obs[2][alive], batch.obs[3][alive])


def test_config_errors_before_compiling():
    with pytest.raises(ValueError, match=r"num_minibatches=32 does not divide .* 300"):
        small_config(num_envs=100, unroll_length=3, ppo=PPOConfig(num_minibatches=32))
    with pytest.raises(ValueError, match=r"invalid env 'no_such_env'.*inverted_pendulum"):
        small_config(env="no_such_env")
    with pytest.raises(ValueError, match="actor_lr must be > 0"):
        Hyperparams(actor_lr=0.0)
    with pytest.raises(ValueError, match="num_envs must be a positive int"):
        small_config(num_envs=0)
    with pytest.raises(ValueError, match="total_steps=10 is less than one update"):
        small_config(total_steps=10)
    with pytest.raises(ValueError, match="invalid backend"):
        small_config(backend="bullet")


def test_importing_the_trainer_prints_nothing():
    """MJX's 'Failed to import warp' notice (no NVIDIA Warp on a CPU) stays off the output."""
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-c", "import cimppo_jax.brax.runner"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert "warp" not in out.stdout.lower() and out.stdout == ""


def test_observation_size_compiles_nothing():
    """Brax's own ``observation_size`` resets eagerly: hundreds of one-op compiles (20 s
    here on MJX); a run asks for it when it writes its policy files."""
    from cimppo_jax.brax.trainer import observation_size

    config = small_config()
    env = make_env(config.env, config.backend, config.episode_length, config.action_repeat)
    compiled = []
    watching = [True]

    def listen(event, duration, **_):
        if watching[0] and event == "/jax/core/compile/backend_compile_duration":
            compiled.append(duration)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        size = observation_size(env)
    finally:
        watching[0] = False
    assert size == 4  # inverted_pendulum: cart position, pole angle and their velocities
    assert compiled == []
