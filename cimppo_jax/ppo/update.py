"""The PPO update: GAE, then epochs x minibatches of the configured penalty, in pure JAX.

This is the one update function of the project. The fused Brax trainer calls it inside its
jitted training step; the Gymnasium host adapter calls the very same function on batches
collected on the host. Nothing here knows where the batch came from.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from cimppo_jax.gae import gae
from cimppo_jax.kl import gaussian_kl
from cimppo_jax.losses import gaussian_entropy, policy_loss, value_loss
from cimppo_jax.networks import param_labels, policy_distribution
from cimppo_jax.normalizer import update_running_stats
from cimppo_jax.objectives import adapt_kl_beta
from cimppo_jax.ppo.agent import AgentParams, apply_agent, init_agent
from cimppo_jax.ppo.config import Hyperparams, PPOConfig


@struct.dataclass
class Transition:
    """A time-major rollout ``[T, N, ...]``.

    ``next_obs[t]`` is the true observation after ``action[t]``: the final observation when
    the episode ended at ``t`` (not the reset one). ``terminated`` means no bootstrap,
    ``truncated`` a time limit (bootstrap from ``next_obs``, cut the lambda-trace).
    ``action`` is the sampled, unclipped action.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    next_obs: jax.Array


@struct.dataclass
class LearnerState:
    """What learning carries from one update to the next."""

    params: AgentParams
    opt_state: optax.OptState
    beta: jax.Array
    key: jax.Array
    num_updates: jax.Array


def make_optimizer(config: PPOConfig) -> optax.GradientTransformation:
    """Adam (and global-norm clipping) without the learning rate, which is traced."""
    parts = [optax.scale_by_adam(eps=config.adam_eps)]
    if config.max_grad_norm is not None:
        parts.insert(0, optax.clip_by_global_norm(config.max_grad_norm))
    return optax.chain(*parts)


def init_learner(network, config: PPOConfig, hparams: Hyperparams, obs_size, key):
    """A fresh :class:`LearnerState`; KL-PPO's beta starts at ``penalty.init_beta``."""
    key, init_key = jax.random.split(key)
    params = init_agent(network, obs_size, init_key)
    opt_state = make_optimizer(config).init(params.network)
    beta = jnp.asarray(hparams.penalty.init_beta, jnp.float32)
    return LearnerState(params, opt_state, beta, key, jnp.zeros((), jnp.int32))


def explained_variance(predictions, targets):
    """``1 - Var[targets - predictions] / Var[targets]`` (NaN-free: 0 when Var is 0)."""
    var = jnp.var(targets)
    return jnp.where(var > 0, 1.0 - jnp.var(targets - predictions) / jnp.where(var > 0, var, 1), 0)


def make_update(network, config: PPOConfig):
    """Builds ``update(learner, batch, hparams) -> (learner, metrics)``.

    One call is one iteration of Algorithm 1 / Algorithm 2 (and of Clip-PPO):

    1. With the parameters before the update (the "old" policy), compute the old Gaussian
       parameters, log-probabilities and values of the batch, and GAE advantages.
    2. ``num_epochs`` passes, each over ``num_minibatches`` shuffled minibatches, of Adam on
       ``policy_loss + vf_coef * value_loss - ent_coef * entropy``, with separate learning
       rates for the actor and the critic parameters.
    3. KL-PPO: ``beta <- adapt_kl_beta(beta, KL(pi_old || pi_new))`` with the mean KL over
       the batch after the update (Algorithm 1).
    4. Merge the batch's observations into the running normaliser. Doing this last keeps
       the statistics fixed during the epochs, so the first minibatch's ratio is exactly 1.

    ``metrics`` are scalars: means over all minibatches of the loss diagnostics, plus
    explained variance, the updated beta and the post-update KL when KL-PPO uses it.
    """
    optimizer = make_optimizer(config)
    norm = config.normalize_obs

    def loss_fn(net_params, params, mb, beta, hparams, key):
        mean, std, values = apply_agent(
            network, params.replace(network=net_params), mb["obs"], norm
        )
        log_prob = policy_distribution(mean, std).log_prob(mb["action"])
        adv = mb["advantages"]
        if config.normalize_advantages:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        p_loss, diag = policy_loss(
            hparams.penalty, log_prob, mb["log_prob"], adv,
            mb["mean"], mb["std"], mean, std, beta=beta, key=key,
        )  # fmt: skip
        v_clip = hparams.value_clip if config.clip_value_loss else None
        v_loss = value_loss(values, mb["returns"], mb["values"], v_clip)
        entropy = gaussian_entropy(std).mean()
        total = p_loss + hparams.vf_coef * v_loss - hparams.ent_coef * entropy
        diag.update(policy_loss=p_loss, value_loss=v_loss, entropy=entropy)
        return total, diag

    def update(learner: LearnerState, batch: Transition, hparams: Hyperparams):
        num_steps, num_envs = batch.reward.shape[:2]
        batch_size = num_steps * num_envs
        config.check_batch(batch_size)
        params = learner.params
        mean_old, std_old, values = apply_agent(network, params, batch.obs, norm)
        _, _, next_values = apply_agent(network, params, batch.next_obs, norm)
        log_prob_old = policy_distribution(mean_old, std_old).log_prob(batch.action)
        advantages, returns = gae(
            batch.reward * hparams.reward_scale, values, next_values,
            batch.terminated, batch.truncated, hparams.gamma, hparams.gae_lambda,
        )  # fmt: skip
        data = {
            "obs": batch.obs, "action": batch.action, "log_prob": log_prob_old,
            "mean": mean_old, "std": std_old, "values": values,
            "advantages": advantages, "returns": returns,
        }  # fmt: skip
        data = jax.tree.map(lambda x: x.reshape((batch_size,) + x.shape[2:]), data)
        labels = param_labels(params.network)
        lrs = {"actor": hparams.actor_lr, "critic": hparams.critic_lr}

        def minibatch_step(carry, mb):
            net, opt_state, key = carry
            key, loss_key = jax.random.split(key)
            grads, diag = jax.grad(loss_fn, has_aux=True)(
                net, params, mb, learner.beta, hparams, loss_key
            )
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
        metrics = jax.tree.map(jnp.mean, diags)
        new_params = params.replace(network=net)

        beta = learner.beta
        if hparams.penalty.penalty == "kl":
            mean_new, std_new, _ = apply_agent(network, new_params, batch.obs, norm)
            kl_after = jnp.mean(gaussian_kl(mean_old, std_old, mean_new, std_new))
            pen = hparams.penalty
            beta = adapt_kl_beta(beta, kl_after, pen.d_targ, pen.beta_min, pen.beta_max)
            metrics["kl_after_update"] = kl_after
        if norm:
            new_params = new_params.replace(
                obs_stats=update_running_stats(params.obs_stats, batch.obs)
            )
        metrics["beta"] = beta
        metrics["explained_variance"] = explained_variance(data["values"], data["returns"])
        learner = LearnerState(new_params, opt_state, beta, key, learner.num_updates + 1)
        return learner, metrics

    return update
