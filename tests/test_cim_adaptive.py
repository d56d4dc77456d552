"""The adaptive-alpha CIM (``cim_adaptive``): Algorithm 1's rule on alpha, the surrogate,
the update that carries alpha, and a tiny Gymnasium grid run that logs and resumes it."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_gym_grid import CONFIG as GRID_CONFIG
from test_update import ACT, PPO, batch, learner_for, run_update

from cimppo_jax import (
    PenaltyConfig,
    adapt_cim_alpha,
    adapt_kl_beta,
    gaussian_kl,
    get_penalty,
    policy_loss,
)
from cimppo_jax.gym.runner import run_gym
from cimppo_jax.penalties.cim_adaptive import TARGET_GRID, adaptive_cim
from cimppo_jax.ppo.config import Hyperparams
from cimppo_jax.runs import RunOptions, read_rows


@pytest.mark.parametrize(
    "alpha, cim, want",
    [
        (4.0, 6.0e-4, 2.0),  # below target / 1.5 = 6.67e-4: halved
        (4.0, 7.0e-4, 4.0),  # inside [target / 1.5, 1.5 target]: kept
        (4.0, 1.0e-3, 4.0),
        (4.0, 1.5e-3, 4.0),  # the bounds themselves keep it (strict inequalities)
        (4.0, 1.6e-3, 8.0),  # above 1.5 target: doubled
        (8.0e3, 1.0, 1.0e4),  # doubled, clipped to alpha_max
        (1.5e-3, 0.0, 1.0e-3),  # halved, clipped to alpha_min
    ],
)
def test_halve_or_double_by_the_measured_cim(alpha, cim, want):
    got = adapt_cim_alpha(jnp.float32(alpha), jnp.float32(cim), 1e-3, 1e-3, 1e4)
    assert float(got) == pytest.approx(want, rel=1e-6)
    # Exactly Algorithm 1's rule on KL's beta, and the table entry reads the config.
    assert float(got) == float(adapt_kl_beta(jnp.float32(alpha), jnp.float32(cim), 1e-3, 1e-3, 1e4))
    config = PenaltyConfig(penalty="cim_adaptive", cim_target=1e-3)
    assert float(get_penalty("cim_adaptive").adapt(config, alpha, cim)) == float(got)


def test_the_table_entry_and_its_config():
    entry = get_penalty("cim_adaptive")
    assert entry.tuning == ("cim_target", TARGET_GRID) and len(TARGET_GRID) == 5
    assert entry.adapt_metric == "cim_after_update"
    config = PenaltyConfig(penalty="cim_adaptive", alpha=3.0)
    assert (config.cim_target, config.alpha_min, config.alpha_max) == (1e-3, 1e-3, 1e4)
    # KL-PPO's start carried through CIM^2 ~ KL / (2d); alpha is not read.
    assert entry.initial_coef(config, 4) == 4.0 and entry.initial_coef(config, 1) == 1.0
    assert entry.initial_coef(config.replace(init_beta=0.25), 3) == 1.5
    assert get_penalty("kl").initial_coef(config, 4) == 0.5
    with pytest.raises(ValueError, match="cim_target must be > 0"):
        PenaltyConfig(penalty="cim_adaptive", cim_target=0.0)
    with pytest.raises(ValueError, match="need 0 < alpha_min <= alpha_max"):
        PenaltyConfig(penalty="cim_adaptive", alpha_min=2.0, alpha_max=1.0)


def test_the_surrogate_penalises_the_squared_gaussian_cim_with_the_carried_alpha():
    rng = np.random.default_rng(0)
    m0, m1 = rng.normal(size=(2, 16, 2)).astype(np.float32)
    s0 = np.exp(0.3 * rng.normal(size=(16, 2))).astype(np.float32)
    s1 = (s0 * 1.2).astype(np.float32)
    adv = rng.normal(size=16).astype(np.float32)
    lp = np.zeros(16, np.float32)
    config = PenaltyConfig(penalty="cim_adaptive", alpha=3.0, kernel="triangular")
    d = np.concatenate([m1 - m0, s1 - s0], axis=1).astype(np.float64)
    # The kernel size is always the component rule's, max([s, s / sqrt 2], floor), s the old
    # std averaged over states; the kernel and sigma_rule fields are not read.
    s_bar = s0.astype(np.float64).mean(axis=0)
    sigma = np.maximum(np.concatenate([s_bar, s_bar / np.sqrt(2)]), config.sigma_floor)
    cim2 = np.mean(-np.expm1(-((d / sigma) ** 2) / 2))
    loss, diag = policy_loss(config, lp, lp, adv, m0, s0, m1, s1, beta=0.25)
    np.testing.assert_allclose(float(loss), -(np.mean(adv) - 0.25 * cim2), rtol=1e-5)
    # No beta: it starts at 2 d init_beta = 2 (d = 2), whatever alpha says.
    loss, diag = policy_loss(config, lp, lp, adv, m0, s0, m1, s1)
    np.testing.assert_allclose(float(loss), -(np.mean(adv) - 2.0 * cim2), rtol=1e-5)
    assert float(diag["beta"]) == 2.0
    np.testing.assert_allclose(float(jnp.mean(adaptive_cim(config, m0, s0, m1, s1))), cim2, 1e-5)
    assert float(jnp.mean(adaptive_cim(config.replace(sigma_rule="fixed"), m0, s0, m1, s1))) == (
        pytest.approx(cim2, rel=1e-5)
    )  # sigma_rule does not change the measure
    # With the component rule, for small steps of a state-independent std,
    # CIM^2 = KL / (2d) to second order (d = 2 here).
    comp = config.replace(sigma_floor=1e-3)
    s = np.broadcast_to(s0[:1], s0.shape)
    m, sn = m0 + 1e-2 * (m1 - m0), s * (1 + 1e-2 * rng.normal(size=s.shape)).astype(np.float32)
    kl = float(jnp.mean(gaussian_kl(m0, s, m, sn)))
    np.testing.assert_allclose(float(jnp.mean(adaptive_cim(comp, m0, s, m, sn))), kl / 4, 1e-2)


@pytest.mark.parametrize("d", [1, 2, 4])
def test_the_start_matches_kl_ppos_first_penalty(d):
    """``alpha_0 CIM^2 = init_beta KL`` to second order, for mean and std steps alike: the
    adaptive CIM's first update is penalised as KL-PPO's is (``alpha_0 = 2 d init_beta``)."""
    rng = np.random.default_rng(d)
    m0 = rng.normal(size=(64, d)).astype(np.float32)
    s = np.broadcast_to(np.exp(0.5 * rng.normal(size=(1, d))), (64, d)).astype(np.float32)
    config = PenaltyConfig(penalty="cim_adaptive", init_beta=0.5, sigma_floor=1e-4)
    alpha0 = get_penalty("cim_adaptive").initial_coef(config, d)
    assert alpha0 == 2 * d * 0.5
    for step_mean, step_std in ((1e-2, 0.0), (0.0, 1e-2), (1e-2, 1e-2)):
        m1 = m0 + step_mean * s * rng.normal(size=m0.shape).astype(np.float32)
        s1 = s * (1 + step_std * rng.normal(size=s.shape)).astype(np.float32)
        kl = float(jnp.mean(gaussian_kl(m0, s, m1, s1)))
        cim2 = float(jnp.mean(adaptive_cim(config, m0, s, m1, s1)))
        np.testing.assert_allclose(alpha0 * cim2, config.init_beta * kl, rtol=2e-2)


def test_one_update_carries_and_logs_alpha():
    hp = Hyperparams(actor_lr=1e-2, penalty=PenaltyConfig(penalty="cim_adaptive", init_beta=0.5))
    _, fresh = learner_for(PPO, hp)
    start = 2 * ACT * 0.5
    assert float(fresh.beta) == start  # the learner starts at 2 d init_beta
    learner, metrics = run_update(PPO, hp, batch(jax.random.PRNGKey(0)))
    value = float(metrics["cim_after_update"])
    assert value > 0
    want = adapt_cim_alpha(start, value, hp.penalty.cim_target, 1e-3, 1e4)
    assert float(learner.beta) == float(metrics["beta"]) == float(want) != start


def test_a_gym_grid_logs_alpha_per_update_and_resumes_it_exactly(tmp_path):
    """Two targets x two seeds in one program: alpha is carried per row by the rule, logged
    as ``beta`` beside ``cim_after_update``, and a stopped run resumes it from its checkpoint."""
    # Pendulum's d = 1: alpha starts at 2 d init_beta = 2.
    pen = PenaltyConfig(penalty="cim_adaptive", init_beta=1.0, kernel="triangular")
    config = GRID_CONFIG.replace(hparams=GRID_CONFIG.hparams.replace(penalty=pen))
    grid = {"cim_target": [1e-6, 1.0]}  # far below and far above any step: double, halve
    whole, part = tmp_path / "whole", tmp_path / "part"
    opts = dict(chunk_updates=1, checkpoint_every=1, eval_every=0, progress=False)
    run_gym(config, [0, 1], out_dir=whole, grid=grid, options=RunOptions(**opts))
    run_gym(config, [0, 1], out_dir=part, grid=grid, options=RunOptions(stop_after=2, **opts))
    run_gym(config, [0, 1], out_dir=part, grid=grid, resume=True, options=RunOptions(**opts))

    def table(out):
        rows = read_rows(out / "metrics.csv")
        return {
            (float(r["cim_target"]), int(r["seed"]), int(r["update"])): (
                float(r["beta"]),
                float(r["cim_after_update"]),
            )
            for r in rows
        }

    got, resumed = table(whole), table(part)
    assert len(got) == len(resumed) == 2 * 2 * 3
    # The envs are not checkpointed (a resumed Gymnasium run resets them, gym/runner.py),
    # so update 3 sees other experience; alpha goes on from the checkpoint's all the same.
    assert {k: v for k, v in resumed.items() if k[2] < 3} == {
        k: v for k, v in got.items() if k[2] < 3
    }
    for rows in (got, resumed):
        for (target, seed, update), (alpha, cim) in rows.items():
            before = 2.0 if update == 1 else rows[(target, seed, update - 1)][0]
            assert alpha == float(adapt_cim_alpha(before, cim, target, 1e-3, 1e4))
            assert alpha == (2.0 * 2**update if target < 1e-3 else 2.0 / 2**update)
