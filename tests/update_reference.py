"""A frozen copy of ``make_update`` as it was before the update was sped up (issue 31).

Kept only as the reference that :mod:`test_update_equal` compares the live update with:
every speed-up must leave the numbers where this one puts them, to float rounding. Do not
edit it to follow the live code; the live code follows it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from cimppo_jax.penalties import get_penalty
from cimppo_jax.ppo.agent import apply_agent
from cimppo_jax.ppo.config import PPOConfig
from cimppo_jax.ppo.gae import gae
from cimppo_jax.ppo.losses import gaussian_entropy, policy_loss, value_loss
from cimppo_jax.ppo.networks import param_labels, policy_distribution
from cimppo_jax.ppo.normalizer import update_running_stats
from cimppo_jax.ppo.update import (
    LearnerState,
    Transition,
    explained_variance,
    lr_fraction,
    make_optimizer,
    scale_rewards,
)


def make_reference_update(network, config: PPOConfig, axis_name=None):
    """``make_update`` of main at a10335c (the module docstring)."""
    optimizer = make_optimizer(config)
    norm = config.normalize_obs

    def pmean(x):
        return x if axis_name is None else jax.lax.pmean(x, axis_name)

    def loss_fn(net_params, params, mb, beta, hparams, key):
        mean, std, values = apply_agent(
            network, params.replace(network=net_params), mb["obs"], norm
        )
        log_prob = policy_distribution(mean, std).log_prob(mb["action"])
        adv = mb["advantages"]
        w = mb.get("valid")
        if config.normalize_advantages and w is None:
            adv_mean = pmean(adv.mean())
            adv_std = jnp.sqrt(pmean(jnp.mean((adv - adv_mean) ** 2)))
            adv = (adv - adv_mean) / (adv_std + 1e-8)
        elif config.normalize_advantages:  # the valid samples' statistics
            n = jnp.maximum(pmean(jnp.sum(w)), 1e-8)
            adv_mean = pmean(jnp.sum(w * adv)) / n
            adv_std = jnp.sqrt(pmean(jnp.sum(w * (adv - adv_mean) ** 2)) / n)
            adv = (adv - adv_mean) / (adv_std + 1e-8)
        p_loss, diag = policy_loss(
            hparams.penalty,
            log_prob,
            mb["log_prob"],
            adv,
            mb["mean"],
            mb["std"],
            mean,
            std,
            beta=beta,
            key=key,
            valid=w,
        )
        v_clip = hparams.value_clip if config.clip_value_loss else None
        v_loss = value_loss(values, mb["returns"], mb["values"], v_clip, weights=w)
        entropy = gaussian_entropy(std)
        if w is None:
            entropy = entropy.mean()
        else:
            entropy = jnp.sum(w * entropy) / jnp.maximum(jnp.sum(w), 1.0)
        total = p_loss + hparams.vf_coef * v_loss - hparams.ent_coef * entropy
        diag.update(policy_loss=p_loss, value_loss=v_loss, entropy=entropy)
        return total, diag

    def update(learner: LearnerState, batch: Transition, hparams):
        num_steps, num_envs = batch.reward.shape[:2]
        batch_size = num_steps * num_envs
        config.check_batch(batch_size)
        penalty = get_penalty(hparams.penalty.penalty)
        params = learner.params
        reward_stats, return_acc = learner.reward_stats, learner.return_acc
        reward = batch.reward
        w = None if batch.valid is None else batch.valid.astype(jnp.float32)
        if config.normalize_reward:
            done = jnp.maximum(batch.terminated, batch.truncated)
            reward_stats, return_acc, reward = scale_rewards(
                reward_stats, return_acc, reward, done, hparams.gamma, axis_name, weights=w
            )
        if batch.log_prob is None or batch.value is None:
            mean_old, std_old, values = apply_agent(network, params, batch.obs, norm)
            log_prob_old = policy_distribution(mean_old, std_old).log_prob(batch.action)
        if batch.log_prob is not None:
            mean_old, std_old, log_prob_old = batch.mean, batch.std, batch.log_prob
        if batch.value is not None:
            values = batch.value
        _, _, next_values = apply_agent(network, params, batch.next_obs, norm)
        advantages, returns = gae(
            reward * hparams.reward_scale,
            values,
            next_values,
            batch.terminated,
            batch.truncated,
            hparams.gamma,
            hparams.gae_lambda,
        )
        data = {
            "obs": batch.obs,
            "action": batch.action,
            "log_prob": log_prob_old,
            "mean": mean_old,
            "std": std_old,
            "values": values,
            "advantages": advantages,
            "returns": returns,
        }
        if w is not None:
            data["valid"] = w
        data = jax.tree.map(lambda x: x.reshape((batch_size,) + x.shape[2:]), data)
        labels = param_labels(params.network)
        frac = lr_fraction(learner, config)
        lrs = {"actor": hparams.actor_lr * frac, "critic": hparams.critic_lr * frac}

        def minibatch_step(carry, mb):
            net, opt_state, key = carry
            key, loss_key = jax.random.split(key)
            grads, diag = jax.grad(loss_fn, has_aux=True)(
                net, params, mb, learner.beta, hparams, loss_key
            )
            grads = pmean(grads)
            updates, opt_state = optimizer.update(grads, opt_state, net)
            updates = jax.tree.map(lambda u, lab: -lrs[lab] * u, updates, labels)
            return (optax.apply_updates(net, updates), opt_state, key), diag

        def epoch(carry, _):
            net, opt_state, key = carry
            key, perm_key = jax.random.split(key)
            perm = jax.random.permutation(perm_key, batch_size)
            shuffled = jax.tree.map(
                lambda x: x[perm].reshape((config.num_minibatches, -1) + x.shape[1:]), data
            )
            return jax.lax.scan(minibatch_step, (net, opt_state, key), shuffled)

        key, sgd_key = jax.random.split(learner.key)
        (net, opt_state, _), diags = jax.lax.scan(
            epoch, (params.network, learner.opt_state, sgd_key), None, length=config.num_epochs
        )
        metrics = jax.tree.map(lambda x: pmean(jnp.mean(x)), diags)
        new_params = params.replace(network=net)

        beta = learner.beta
        if penalty.adapt is not None:
            mean_new, std_new, _ = apply_agent(network, new_params, batch.obs, norm)
            stat = penalty.adapt_statistic(hparams.penalty, mean_old, std_old, mean_new, std_new)
            if w is None:
                value = pmean(jnp.mean(stat))
            else:
                value = pmean(jnp.sum(w * stat)) / jnp.maximum(pmean(jnp.sum(w)), 1e-8)
            beta = penalty.adapt(hparams.penalty, beta, value)
            metrics[penalty.adapt_metric] = value
        if norm:
            new_params = new_params.replace(
                obs_stats=update_running_stats(params.obs_stats, batch.obs, w, axis_name=axis_name)
            )
        metrics["beta"] = beta
        metrics["explained_variance"] = pmean(
            explained_variance(data["values"], data["returns"], data.get("valid"))
        )
        learner = learner.replace(
            params=new_params,
            opt_state=opt_state,
            beta=beta,
            key=key,
            num_updates=learner.num_updates + 1,
            reward_stats=reward_stats,
            return_acc=return_acc,
        )
        return learner, metrics

    return update
