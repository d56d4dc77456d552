"""The PPO update: GAE, then epochs x minibatches of the configured penalty, in pure JAX.

This is the one update function of the project. The fused Brax trainer calls it inside its
jitted training step; the Gymnasium host adapter calls the very same function on batches
collected on the host. Nothing here knows where the batch came from, nor which penalty it
optimises: the surrogate and its per-update adaptation come from the penalty table
(:mod:`cimppo_jax.penalties`).

Data parallelism: ``make_update(network, config, axis_name="batch")`` gives an update for a
caller that maps it over a named axis of batch shards (``jax.vmap``/``shard_map``/``pmap``
with that axis name): gradients, metrics, advantage statistics, the penalty's adaptation
statistic and the observation and reward normalisers are averaged over the axis, so every
shard takes the same step and the parameters stay identical across it.

Masked transitions: ``Transition.valid`` (optional, 0/1 ``[T, N]``) marks the steps that
are experience. A rollout whose envs reset one step after an episode ends (envpool) has
a step that is none: the reset itself. GAE cuts the trace at the episode's end, before it
(eq. 4, 7); everything else weighs it zero: the loss (see :mod:`cimppo_jax.ppo.losses`),
the advantage statistics, the observation and reward normalisers, the explained variance
and the penalty's adaptation statistic. ``valid=None`` (every other rollout) computes the
update exactly as without the field.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from cimppo_jax.penalties import get_penalty
from cimppo_jax.ppo import shuffle
from cimppo_jax.ppo.agent import AgentParams, apply_agent, init_agent
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.gae import gae
from cimppo_jax.ppo.losses import gaussian_entropy, policy_loss, value_loss
from cimppo_jax.ppo.networks import param_labels, policy_distribution
from cimppo_jax.ppo.normalizer import RunningStats, init_running_stats, update_running_stats


@struct.dataclass
class Transition:
    """A time-major rollout ``[T, N, ...]``.

    ``next_obs[t]`` is the true observation after ``action[t]``: the final observation when
    the episode ended at ``t`` (not the reset one). ``terminated`` means no bootstrap,
    ``truncated`` a time limit (bootstrap from ``next_obs``, cut the lambda-trace).
    ``action`` is the sampled, unclipped action.

    ``log_prob``, ``mean``, ``std`` and ``value`` (optional, all or none of the first
    three) are the acting policy's log-probability of ``action``, Gaussian and ``V(obs)``,
    as the rollout computed them with the parameters the update starts from; the update
    computes what is missing.

    ``valid`` (optional, 0/1 ``[T, N]``): which steps are experience (module docstring);
    ``None``: all of them.

    ``next_value`` (optional, ``[T, N]``): ``V(next_obs)`` with the same parameters, as
    :func:`cimppo_jax.ppo.bootstrap.next_values` builds it from ``value`` (needed only where
    the episode did not terminate); ``None``: the update runs the critic on ``next_obs``.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    next_obs: jax.Array
    log_prob: jax.Array | None = None
    mean: jax.Array | None = None
    std: jax.Array | None = None
    value: jax.Array | None = None
    valid: jax.Array | None = None
    next_value: jax.Array | None = None


@struct.dataclass
class LearnerState:
    """What learning carries from one update to the next.

    Attributes:
      params: network weights and observation statistics.
      opt_state: Adam's state.
      beta: the penalty's adaptive coefficient (KL-PPO's beta, ``cim_adaptive``'s alpha;
        carried unchanged otherwise).
      key: PRNG key of the SGD epochs.
      num_updates: updates done.
      reward_stats: running statistics of the discounted return (reward normalisation).
      return_acc: per-env discounted return accumulator ``[N]`` of the same.
      horizon: total updates of the run (the learning-rate schedule's length).
    """

    params: AgentParams
    opt_state: optax.OptState
    beta: jax.Array
    key: jax.Array
    num_updates: jax.Array
    reward_stats: RunningStats
    return_acc: jax.Array
    horizon: jax.Array


def _clip(config: PPOConfig) -> optax.GradientTransformation:
    clip = optax.clip_by_global_norm(config.max_grad_norm)
    if config.grad_clip == "global":
        return clip
    # One norm per parameter group: the policy penalty's gradient never scales the critic's.
    return optax.multi_transform({"actor": clip, "critic": clip}, param_labels)


def make_optimizer(config: PPOConfig) -> optax.GradientTransformation:
    """Adam (after gradient-norm clipping) without the learning rate, which is traced."""
    parts = [optax.scale_by_adam(eps=config.adam_eps)]
    if config.max_grad_norm is not None:
        parts.insert(0, _clip(config))
    return optax.chain(*parts)


def init_learner(
    network, config: PPOConfig, hparams: Hyperparams, obs_size, key, *, num_envs=1, num_updates=1
):
    """A fresh :class:`LearnerState`; the penalty's carried coefficient starts at its
    ``Penalty.initial_coef`` (``init_beta``; the adaptive CIM's ``2 d init_beta``).

    ``num_envs`` sizes the reward normaliser's return accumulator; ``num_updates`` is the
    run's length, over which ``config.anneal_lr`` decays the learning rates.
    """
    key, init_key = jax.random.split(key)
    params = init_agent(network, obs_size, init_key)
    opt_state = make_optimizer(config).init(params.network)
    start = get_penalty(hparams.penalty.penalty).initial_coef(hparams.penalty, network.action_dim)
    beta = jnp.asarray(start, jnp.float32)
    return LearnerState(
        params=params,
        opt_state=opt_state,
        beta=beta,
        key=key,
        num_updates=jnp.zeros((), jnp.int32),
        reward_stats=init_running_stats(()),
        return_acc=jnp.zeros((num_envs,), jnp.float32),
        horizon=jnp.asarray(num_updates, jnp.int32),
    )


def explained_variance(predictions, targets, weights=None):
    """``1 - Var[targets - predictions] / Var[targets]`` (NaN-free: 0 when Var is 0).

    ``weights`` (optional, 0/1): the variances over the samples with weight 1.
    """
    if weights is None:
        var_of = jnp.var
    else:
        n = jnp.maximum(jnp.sum(weights), 1.0)

        def var_of(x):
            mean = jnp.sum(weights * x) / n
            return jnp.sum(weights * (x - mean) ** 2) / n

    var = var_of(targets)
    return jnp.where(var > 0, 1.0 - var_of(targets - predictions) / jnp.where(var > 0, var, 1), 0)


def lr_fraction(learner: LearnerState, config: PPOConfig):
    """The learning-rate multiplier of the next update: 1, or the linear decay."""
    if not config.anneal_lr:
        return jnp.ones((), jnp.float32)
    horizon = jnp.maximum(learner.horizon, 1).astype(jnp.float32)
    frac = 1.0 - learner.num_updates.astype(jnp.float32) / horizon
    return jnp.maximum(frac, 1.0 / horizon)  # stays > 0 past the end (e.g. a longer resume)


def scale_rewards(reward_stats, return_acc, reward, done, gamma, axis_name=None, weights=None):
    """Gymnasium ``NormalizeReward``'s estimator over a batch ``[T, N]``.

    ``G_t = gamma G_{t-1} (1 - done_{t-1}) + r_t`` per env; the rewards are divided by the
    running std of ``G`` (statistics merged after this batch). ``weights`` (optional, 0/1
    ``[T, N]``): the steps whose ``G`` enters the statistics. Returns
    ``(reward_stats, return_acc, scaled_reward)``.
    """

    def step(acc, xs):
        r, d = xs
        acc = acc * gamma + r
        return acc * (1.0 - d), acc

    masked = reward if weights is None else reward * weights  # a masked step adds nothing
    return_acc, returns = jax.lax.scan(step, return_acc, (masked, done))
    reward_stats = update_running_stats(reward_stats, returns, weights, axis_name=axis_name)
    return reward_stats, return_acc, reward / jnp.sqrt(reward_stats.var + 1e-8)


def make_update(network, config: PPOConfig, axis_name=None):
    """Builds ``update(learner, batch, hparams) -> (learner, metrics)``.

    One call is one iteration of Algorithm 1 / Algorithm 2 (and of Clip-PPO):

    1. Optionally scale the rewards by the running std of the discounted return.
    2. With the parameters before the update (the "old" policy), compute the old Gaussian
       parameters, log-probabilities and values of the batch, and GAE advantages.
    3. ``num_epochs`` passes, each over ``num_minibatches`` shuffled minibatches, of Adam on
       ``policy_loss + vf_coef * value_loss - ent_coef * entropy``, with separate learning
       rates for the actor and the critic parameters (optionally annealed).
    4. The penalty's adaptation, if it has one (KL-PPO: ``beta <- adapt_kl_beta(beta,
       KL(pi_old || pi_new))`` with the mean KL over the batch after the update,
       Algorithm 1; ``cim_adaptive``: the same rule on alpha and the mean CIM^2).
    5. Merge the batch's observations into the running normaliser. Doing this last keeps
       the statistics fixed during the epochs, so the first minibatch's ratio is exactly 1.

    ``axis_name`` (optional) names the mapped axis of a data-parallel caller (see the
    module docstring); ``None`` is the single-device update.

    ``metrics`` are scalars: means over all minibatches of the loss diagnostics, plus
    explained variance, the updated coefficient and the penalty's adaptation statistic.
    """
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

    def update(learner: LearnerState, batch: Transition, hparams: Hyperparams):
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
        if batch.next_value is not None:
            next_values = batch.next_value
        else:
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
            perm = shuffle.permutation(perm_key, batch_size)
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
