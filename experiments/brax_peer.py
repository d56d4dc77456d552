"""Our Clip-PPO against Brax's own PPO trainer on one task: the same settings, the same seeds.

    python -m experiments.brax_peer --env CartpoleSwingup --total-steps 10000000 --seeds 5 \\
        --out runs/peer-cartpole

Ours is the sweep's Clip-PPO run of the task's ``tuned`` preset (for a MuJoCo Playground DM
Control task: Playground's published Brax-PPO settings with the CPU env count and epochs,
:func:`cimppo_jax.brax.presets.playground_preset`), trained into ``<out>/ours`` by
:func:`cimppo_jax.sweep.run_sweep`. Brax's trainer (``brax.training.agents.ppo.train``,
unmodified) runs the same settings, mapped argument by argument by :func:`brax_arguments`,
on the env Playground trains with (its ``wrap_for_brax_training``), and each finished seed is
a file ``<out>/brax/seed=S.json``. The same command continues a cut-off comparison: the sweep
resumes from its checkpoints (or is skipped once every seed has its last update), and a Brax
seed with its file is not run again. With ``--keep-rows DIR`` the finished parts (our
sweep's rows and record once every seed is done, each Brax seed's file, the report) are
copied to ``DIR`` as they finish, and restored from it into an empty ``--out``: committing
``DIR`` lets a fresh clone continue with the same command.

The endpoint is each seed's final deterministic evaluation return (ours: the run's last
evaluation, ``num_eval_episodes`` episodes; Brax's: its last evaluation, as many envs, one
episode each). ``report.json`` holds, paired by seed, the difference ours - Brax with its 95%
interval, the non-inferiority test (one-sided paired t of the difference against
``-margin``: "not worse" when p < 0.05) and the equivalence test (TOST at ``+-margin``).

What differs between the two trainers, beyond their code: Brax's trainer has one Adam (eps
1e-8) over both networks and one gradient; ours has one per network (eps ``adam_eps``, the
same learning rate given to both). Both normalise observations and advantages, clip the
policy ratio at epsilon, use no value clipping here and no gradient-norm clip where the
preset has none.
"""

from __future__ import annotations

import argparse
import json
import os
import warnings

import numpy as np

from cimppo_jax import analysis
from cimppo_jax.sweep import SweepSpec, plan, run_sweep
from cimppo_jax.sweep.runner import resume_diff
from experiments.fair.keep import copy_new

#: The equivalence and non-inferiority margin: 5% of a DM Control task's 0-1000 returns.
DEFAULT_MARGIN = 50.0
#: Evaluations Brax runs after its initial one, at most (a divisor of the update count, so
#: that both trainers train the same number of updates).
MAX_EVALS = 10
#: Our sweep's files that ``--keep-rows`` keeps (never its checkpoints).
OUR_FILES = ("config.json", "metrics.csv", "metrics.jsonl")


def _spec(args, resume: bool) -> SweepSpec:
    return SweepSpec(
        env=[args.env],
        penalty=["clip"],
        preset="tuned",
        seeds=args.seeds,
        seed_offset=args.seed,
        total_steps=args.total_steps,
        out=os.path.join(args.out, "ours"),
        resume=resume,
        no_progress=True,
    )


def brax_arguments(config, seed: int) -> dict:
    """The keyword arguments of ``brax.training.agents.ppo.train`` at ``config``'s settings
    (our ``TrainConfig``): one unroll of ``num_envs x unroll_length`` per update
    (``batch_size x num_minibatches == num_envs``), as many epochs, minibatches, updates and
    evaluation episodes, the same discount, GAE, learning rate, entropy and value weights,
    reward scale and clip range; ValueError where a setting has no Brax counterpart."""
    ppo, hp = config.ppo, config.hparams
    if hp.actor_lr != hp.critic_lr:
        raise ValueError(
            f"Brax's trainer has one learning rate; this config has actor_lr {hp.actor_lr} "
            f"and critic_lr {hp.critic_lr}"
        )
    if hp.penalty.penalty != "clip" or ppo.clip_value_loss or ppo.anneal_lr:
        raise ValueError("Brax's trainer runs Clip-PPO without value clipping or annealing")
    if config.num_envs % ppo.num_minibatches:
        raise ValueError(
            f"num_envs {config.num_envs} is not a multiple of num_minibatches {ppo.num_minibatches}"
        )
    updates = config.num_updates
    evals = next(d for d in range(MAX_EVALS, 0, -1) if updates % d == 0)
    return dict(
        num_timesteps=updates * config.steps_per_update,
        num_evals=evals + 1,  # Brax also evaluates before training
        num_envs=config.num_envs,
        batch_size=config.num_envs // ppo.num_minibatches,
        num_minibatches=ppo.num_minibatches,
        unroll_length=config.unroll_length,
        num_updates_per_batch=ppo.num_epochs,
        episode_length=config.max_episode_steps,
        action_repeat=config.action_repeat,
        normalize_observations=ppo.normalize_obs,
        normalize_advantage=ppo.normalize_advantages,
        learning_rate=hp.actor_lr,
        entropy_cost=hp.ent_coef,
        discounting=hp.gamma,
        gae_lambda=hp.gae_lambda,
        reward_scaling=hp.reward_scale,
        clipping_epsilon=hp.penalty.epsilon,
        vf_loss_coefficient=hp.vf_coef,
        max_grad_norm=ppo.max_grad_norm,
        num_eval_envs=config.num_eval_episodes,
        deterministic_eval=True,
        seed=seed,
    )


def run_brax_seed(config, seed: int) -> dict:
    """Trains Brax's PPO at ``config``'s settings on ``seed``; ``{"seed", "evals": [[step,
    return], ...], "final_return"}``."""
    from brax.training.agents.ppo import train as ppo_train

    from experiments.bench.brax_reference import (
        _environment,
        device_put_replicated_shim,
        ppo_network_factory,
    )
    from experiments.bench.settings import Setting

    net = config.ppo.network
    factory = ppo_network_factory(
        net.actor_widths, net.critic_widths, net.activation, float(np.exp(net.init_log_std))
    )
    env, wrap_env_fn = _environment(
        Setting(config.env, config.num_envs, config.unroll_length, 1, backend=config.backend)
    )
    evals = []

    def progress(step, metrics):
        evals.append([int(step), float(metrics["eval/episode_reward"])])
        print(f"brax seed {seed}: step {int(step):,} eval return {evals[-1][1]:.1f}", flush=True)

    with device_put_replicated_shim(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ppo_train.train(
            env,
            network_factory=factory,
            wrap_env_fn=wrap_env_fn,
            progress_fn=progress,
            **brax_arguments(config, seed),
        )
    return {"seed": seed, "evals": evals, "final_return": evals[-1][1]}


def our_finals(out_dir) -> dict[int, float]:
    """``{seed: final evaluation return}`` of our runs in ``out_dir`` (their last update)."""
    rows = [r for r in analysis.read_rows(out_dir) if r.get("eval_return") not in (None, "")]
    last = {}
    for r in rows:
        seed, update = int(r["seed"]), int(r["update"])
        if update >= last.get(seed, (-1, None))[0]:
            last[seed] = (update, float(r["eval_return"]))
    return {s: v for s, (_, v) in sorted(last.items())}


def ours_complete(ours_dir, seeds, num_updates: int) -> bool:
    """Whether every one of ``seeds`` has its rows up to update ``num_updates`` in
    ``ours_dir``."""
    last = {}
    for r in analysis.read_rows(ours_dir):
        seed = int(r["seed"])
        last[seed] = max(last.get(seed, -1), int(r["update"]))
    return all(last.get(s, -1) >= num_updates for s in seeds)


def check_record(ours_dir, spec: SweepSpec, runs, what: str) -> None:
    """``ValueError`` (one line, naming ``what``) if ``ours_dir`` records another sweep."""
    if os.path.exists(os.path.join(ours_dir, "config.json")):
        diff = resume_diff(analysis.load_record(ours_dir), spec, runs)
        if diff:
            raise ValueError(f"{what} holds another comparison: " + "; ".join(diff))


def _kept(src_dir, dst_dir, names) -> int:
    # Copies the named files of src_dir that dst_dir lacks (copy_new: a differing file
    # already there stays, with one line naming it).
    return sum(
        copy_new(os.path.join(src_dir, n), os.path.join(dst_dir, n))
        for n in names
        if os.path.exists(os.path.join(src_dir, n))
    )


def _brax_files(d) -> list[str]:
    return sorted(n for n in os.listdir(d) if n.startswith("seed=") and n.endswith(".json"))


def _copy_parts(src, dst, ours: bool) -> int:
    # Our sweep's files (when ``ours``) and every finished Brax seed's file, src to dst.
    copied = _kept(os.path.join(src, "ours"), os.path.join(dst, "ours"), OUR_FILES) if ours else 0
    brax = os.path.join(src, "brax")
    if os.path.isdir(brax):
        copied += _kept(brax, os.path.join(dst, "brax"), _brax_files(brax))
    return copied


def restore(keep_dir, out) -> int:
    """Copies what ``keep_dir`` kept into ``out`` where ``out`` lacks it; returns how many
    files were copied."""
    return _copy_parts(keep_dir, out, ours=True)


def keep(out, keep_dir, ours_done: bool) -> int:
    """Copies the finished parts of ``out`` (our sweep's files once ``ours_done``, the Brax
    seeds' files, the report) into ``keep_dir``; returns how many files were copied."""
    return _copy_parts(out, keep_dir, ours=ours_done) + _kept(out, keep_dir, ["report.json"])


def compare(ours: dict, brax: dict, margin: float) -> dict:
    """The paired comparison of ``{seed: return}`` of ours against Brax's (module doc)."""
    from scipy import stats as st

    seeds = sorted(set(ours) & set(brax))
    d = np.array([ours[s] - brax[s] for s in seeds])
    result = {
        "seeds": seeds,
        "ours": [ours[s] for s in seeds],
        "brax": [brax[s] for s in seeds],
        "difference": analysis.difference(
            {s: ours[s] for s in seeds}, {s: brax[s] for s in seeds}, margin=margin
        ),
        "margin": margin,
    }
    if len(seeds) >= 2:
        p = float(st.ttest_1samp(d, -margin, alternative="greater").pvalue)
        result["non_inferiority"] = {"p": p, "not_worse": p < 0.05}
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.brax_peer",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,
    )
    p.add_argument("--env", default="CartpoleSwingup", help="a Brax or Playground env")
    p.add_argument("--total-steps", type=int, default=10_000_000, help="env steps per run")
    p.add_argument("--seeds", type=int, default=5, help="seeds S, S+1, ..., S+N-1")
    p.add_argument("--seed", type=int, default=0, help="the first seed S")
    p.add_argument("--margin", type=float, default=DEFAULT_MARGIN)
    p.add_argument("--out", required=True)
    p.add_argument(
        "--keep-rows",
        metavar="DIR",
        help="copy each finished part to DIR as it finishes; restore them from DIR first",
    )
    args = p.parse_args(argv)
    if args.seeds < 1 or args.total_steps < 1 or args.margin <= 0:
        p.error("--seeds and --total-steps must be >= 1 and --margin > 0")
    ours_dir = os.path.join(args.out, "ours")
    try:
        runs = plan(_spec(args, resume=False))
        (run,) = runs
        brax_arguments(run.config, 0)  # every setting maps, before anything is written
        if args.keep_rows:
            where = os.path.join(args.keep_rows, "ours")
            check_record(where, _spec(args, True), runs, f"--keep-rows {args.keep_rows!r}")
        check_record(ours_dir, _spec(args, True), runs, f"--out {args.out!r}")
    except ValueError as e:
        p.error(str(e))
    if args.keep_rows:
        restored = restore(args.keep_rows, args.out)
        if restored:
            print(f"keep-rows: {restored} file(s) restored from {args.keep_rows}", flush=True)

    def kept(ours_done: bool) -> None:
        copied = keep(args.out, args.keep_rows, ours_done) if args.keep_rows else 0
        if copied:
            print(f"keep-rows: {copied} file(s) kept in {args.keep_rows}", flush=True)

    num_updates = run.config.num_updates
    if ours_complete(ours_dir, run.seeds, num_updates):
        print(f"ours: finished earlier, skipped ({ours_dir})", flush=True)
    else:
        resume = os.path.exists(os.path.join(ours_dir, "config.json"))
        code = run_sweep(_spec(args, resume), error=p.error)
        if code:  # stopped (Ctrl-C): the same command continues it
            return code
    ours_done = ours_complete(ours_dir, run.seeds, num_updates)
    kept(ours_done)
    brax_dir = os.path.join(args.out, "brax")
    os.makedirs(brax_dir, exist_ok=True)
    brax = {}
    for seed in run.seeds:
        path = os.path.join(brax_dir, f"seed={seed}.json")
        if not os.path.exists(path):
            analysis.write_json(path, run_brax_seed(run.config, seed))
            kept(ours_done)
        with open(path) as f:
            brax[seed] = float(json.load(f)["final_return"])
    result = compare(our_finals(ours_dir), brax, args.margin)
    analysis.write_json(os.path.join(args.out, "report.json"), result)
    kept(ours_done)
    diff, ni = result["difference"], result.get("non_inferiority", {})
    print(
        f"{args.env}: ours - Brax {diff['estimate']:+.1f} (95% CI {diff['ci95'][0]:.1f} to "
        f"{diff['ci95'][1]:.1f}, {len(result['seeds'])} seeds); not worse by {args.margin:g}: "
        f"{ni.get('not_worse')} (p {ni.get('p')}); report in {args.out}/report.json"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
