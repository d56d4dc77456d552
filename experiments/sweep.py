"""Sweeps over tasks, penalties, kernels and seeds; results files, plots and a summary.

Examples::

    python -m experiments.sweep                      # a few-minute default, on Brax
    python -m experiments.sweep --env inverted_pendulum --penalty cim --kernel gaussian --seeds 4
    python -m experiments.sweep --env paper --penalty all --preset tuned --seeds 5

Brax tasks run on the fused trainer (seeds vmapped in one program); Gymnasium Box2D tasks
run on the host adapter (seeds stepped together, the update vmapped over them). Output in
``--out``: ``config.json``, ``metrics.csv`` (+ ``metrics.jsonl``), ``summary.json``,
``curves.png``, and ``checkpoints/`` for ``--resume``.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import sys

import numpy as np

from cimppo_jax.config import PENALTIES, PenaltyConfig
from cimppo_jax.kernels import KERNELS, SIGMA_RULES
from cimppo_jax.ppo.brax_trainer import BACKENDS, brax_env_names
from cimppo_jax.runs.loop import RunOptions
from experiments import stats
from experiments.plots import plot_curves

try:  # the Gymnasium tasks (host adapter)
    from experiments import sweep_gym
except ImportError:  # pragma: no cover - only while the adapter is not installed
    sweep_gym = None

DEFAULT_BRAX_KERNEL = "gaussian"
#: Flags that do not change results: a resumed run may differ in them.
RUN_ONLY_FLAGS = ("resume", "no_progress", "tensorboard", "argv")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m experiments.sweep",
        description="Train PPO variants (clip, kl, cim) over tasks and seeds.",
    )
    p.add_argument(
        "--env",
        nargs="+",
        default=["inverted_pendulum"],
        help="Brax env names and/or Gymnasium tasks (e.g. Pendulum-v1, "
        "LunarLanderContinuous-v2); 'paper' = the paper's four tasks",
    )
    p.add_argument(
        "--penalty", nargs="+", default=["all"], help=f"one or more of {list(PENALTIES)}, or 'all'"
    )
    p.add_argument(
        "--kernel",
        nargs="+",
        default=None,
        help=f"CIM kernel(s) from {list(KERNELS)}; default: the paper's kernel "
        f"for Box2D tasks, {DEFAULT_BRAX_KERNEL} for Brax",
    )
    p.add_argument("--seeds", type=int, default=2, help="number of seeds (0..N-1)")
    p.add_argument("--seed-offset", type=int, default=0, help="first seed")
    p.add_argument(
        "--total-steps",
        type=int,
        default=None,
        help="env steps per run (default: the preset's; 500k for the no-flag run)",
    )
    p.add_argument(
        "--preset",
        default="tuned",
        choices=["tuned", "paper"],
        help="hyper-parameter preset of the Box2D tasks",
    )
    p.add_argument("--out", default=None, help="output directory (default: runs/sweep-<time>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--num-envs", type=int, default=None, help="override the preset's env count")
    p.add_argument("--unroll-length", type=int, default=None, help="override the unroll length")
    p.add_argument(
        "--brax-backend", default="generalized", choices=list(BACKENDS), help="Brax physics backend"
    )
    p.add_argument("--alpha", type=float, default=1.0, help="CIM penalty weight")
    p.add_argument("--sigma", type=float, default=1.0, help="CIM kernel size")
    p.add_argument("--sigma-rule", default="fixed", choices=list(SIGMA_RULES))
    p.add_argument("--estimator", default="params", choices=["params", "samples"])
    p.add_argument("--squared", action="store_true", help="penalise CIM^2")
    p.add_argument("--epsilon", type=float, default=0.2, help="clip range")
    p.add_argument("--d-targ", type=float, default=0.1, help="KL target")
    p.add_argument("--init-beta", type=float, default=0.5, help="initial KL beta")
    p.add_argument(
        "--chunk-updates",
        type=int,
        default=None,
        help="updates per compiled call / checkpoint (default: about 1%% of the run)",
    )
    p.add_argument(
        "--eval-every",
        type=int,
        default=None,
        help="deterministic evaluation every N updates (default: about 10 per run)",
    )
    p.add_argument(
        "--num-eval-envs",
        type=int,
        default=16,
        help="episodes per deterministic evaluation (Brax tasks)",
    )
    p.add_argument("--tensorboard", action="store_true", help="also log to TensorBoard")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    if sweep_gym is not None:
        sweep_gym.add_arguments(p)
    return p  # fmt: skip


def expand_envs(names):
    """``[(kind, env)]`` with kind ``"brax"`` or ``"gym"``; unknown names raise ValueError."""
    brax_names = brax_env_names()
    out = []
    for name in names:
        if name in brax_names:
            out.append(("brax", name))
            continue
        gym = sweep_gym.expand_env(name) if sweep_gym is not None else None
        if gym:
            out.extend(("gym", g) for g in gym)
            continue
        gym_names = sweep_gym.task_names() if sweep_gym is not None else []
        raise ValueError(
            f"unknown env {name!r}; valid choices are Brax envs {brax_names}"
            + (f", Gymnasium tasks {gym_names} or 'paper'" if gym_names else "")
        )
    return list(dict.fromkeys(out))


def expand_penalties(names):
    if names == ["all"] or "all" in names:
        return list(PENALTIES)
    for n in names:
        if n not in PENALTIES:
            raise ValueError(f"unknown penalty {n!r}; valid choices are {list(PENALTIES)} or 'all'")
    return list(dict.fromkeys(names))


def make_cells(args):
    """The (kind, env, penalty, kernel) runs of the sweep, validated before any compile."""
    envs = expand_envs(args.env)
    penalties = expand_penalties(args.penalty)
    for k in args.kernel or []:
        if k not in KERNELS:
            raise ValueError(f"unknown kernel {k!r}; valid choices are {list(KERNELS)}")
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    cells = []
    for kind, env in envs:
        if args.kernel:
            kernels = list(args.kernel)
        elif kind == "gym":
            kernels = [sweep_gym.default_kernel(env)]
        else:
            kernels = [DEFAULT_BRAX_KERNEL]
        for pen in penalties:
            # The kernel only matters for CIM; the other penalties run once, labelled with
            # the first kernel so that every row of metrics.csv has one.
            for kern in kernels if pen == "cim" else kernels[:1]:
                cells.append((kind, env, pen, kern))
    for cell in cells:
        penalty_config(args, cell[2], cell[3])  # raises on bad numbers
    return cells


def penalty_config(args, penalty, kernel) -> PenaltyConfig:
    return PenaltyConfig(
        penalty=penalty, kernel=kernel, sigma_rule=args.sigma_rule, estimator=args.estimator,
        squared=args.squared, alpha=args.alpha, sigma=args.sigma, epsilon=args.epsilon,
        d_targ=args.d_targ, init_beta=args.init_beta,
    )  # fmt: skip


def run_options(args, num_updates) -> RunOptions:
    chunk = args.chunk_updates or max(1, num_updates // 100)
    # An evaluation runs whole episodes without learning: about 5 per run keeps it cheap.
    every = args.eval_every if args.eval_every is not None else max(chunk, num_updates // 5)
    return RunOptions(chunk_updates=chunk, eval_every=every, progress=not args.no_progress,
                      tensorboard=args.tensorboard)  # fmt: skip


def run_brax_cell(args, env, penalty, kernel, out_dir):
    from cimppo_jax.ppo.runner import run_brax
    from experiments.brax_presets import brax_config

    config = brax_config(
        env, penalty_config(args, penalty, kernel), total_steps=args.total_steps,
        num_envs=args.num_envs, unroll_length=args.unroll_length, backend=args.brax_backend,
        num_eval_episodes=args.num_eval_envs,
    )  # fmt: skip
    seeds = range(args.seed_offset, args.seed_offset + args.seeds)
    return run_brax(config, seeds, out_dir=out_dir, resume=args.resume,
                    ids={"env": env, "penalty": penalty, "kernel": kernel},
                    options=run_options(args, config.num_updates))  # fmt: skip


def comparable_args(args) -> dict:
    return {k: v for k, v in sorted(vars(args).items()) if k not in RUN_ONLY_FLAGS + ("out",)}


def prepare_out_dir(args) -> str:
    """Creates ``--out`` (never reusing a non-empty one unless resuming the same sweep)."""
    out = args.out or os.path.join(
        "runs", "sweep-" + datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    )
    cfg_path = os.path.join(out, "config.json")
    if os.path.isdir(out) and os.listdir(out):
        if not args.resume:
            raise FileExistsError(
                f"output directory {out!r} exists and is not empty; pass --resume to continue "
                "that sweep, or choose another --out"
            )
        if os.path.exists(cfg_path):
            with open(cfg_path) as f:
                saved = json.load(f)["args"]
            now = json.loads(json.dumps(comparable_args(args)))
            diff = {k: (saved.get(k), now.get(k)) for k in now.keys() | saved.keys()
                    if saved.get(k) != now.get(k)}  # fmt: skip
            if diff:
                raise ValueError(
                    f"--resume with different settings than {cfg_path}: "
                    + ", ".join(f"{k}: was {a!r}, now {b!r}" for k, (a, b) in sorted(diff.items()))
                )
    elif args.resume:
        raise FileNotFoundError(f"--resume: nothing to resume in {out!r}")
    os.makedirs(out, exist_ok=True)
    if not os.path.exists(cfg_path):
        import jax

        import cimppo_jax

        record = {
            "args": comparable_args(args),
            "command": "python -m experiments.sweep " + " ".join(args.argv),
            "versions": {"cimppo_jax": cimppo_jax.__version__, "jax": jax.__version__},
            "created": datetime.datetime.now().isoformat(timespec="seconds"),
        }
        with open(cfg_path, "w") as f:
            json.dump(record, f, indent=2)
    return out


def read_rows(out_dir):
    path = os.path.join(out_dir, "metrics.csv")
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _f(v):
    return float(v) if v not in (None, "") else float("nan")


def final_returns(rows, last_fraction=0.1):
    """Per (env, penalty, kernel): per-seed final returns and the step they were taken at.

    The final return of a seed is its last deterministic evaluation (``eval_step`` is
    the latest step one was taken at, ``steps`` the last step logged); the final training
    return is the mean episode return over the last ``last_fraction`` of its updates.
    """
    by_cell = {}
    for r in rows:
        key = (r["env"], r["penalty"], r["kernel"])
        by_cell.setdefault(key, {}).setdefault(int(r["seed"]), []).append(r)
    out = {}
    for key, seeds in by_cell.items():
        evals, trains, steps, eval_steps = [], [], [], []
        for seed in sorted(seeds):
            rs = sorted(seeds[seed], key=lambda r: int(r["update"]))
            ev = [r for r in rs if r.get("eval_return") not in (None, "")]
            evals.append(_f(ev[-1]["eval_return"]) if ev else float("nan"))
            eval_steps.append(int(_f(ev[-1]["step"])) if ev else 0)
            tail = rs[-max(1, int(len(rs) * last_fraction)) :]
            vals = np.array([_f(r["episode_return"]) for r in tail])
            trains.append(float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan"))
            steps.append(int(_f(rs[-1]["step"])))
        out[key] = {"seeds": sorted(seeds), "eval": evals, "train": trains,
                    "steps": max(steps), "eval_step": max(eval_steps)}  # fmt: skip
    return out


def common_eval_step(rows) -> int | None:
    """The largest step at which every (cell, seed) in ``rows`` has been evaluated.

    ``None`` when some seed has no evaluation. Cells of one sweep share the evaluation
    schedule, so a comparison capped at this step compares every penalty at the same
    budget, also when a sweep was stopped part-way (later penalties shorter).
    """
    last = {}
    for r in rows:
        if r.get("eval_return") not in (None, ""):
            key = (r["env"], r["penalty"], r["kernel"], r["seed"])
            last[key] = max(last.get(key, 0), int(_f(r["step"])))
    seeds = {(r["env"], r["penalty"], r["kernel"], r["seed"]) for r in rows}
    if not seeds or seeds - last.keys():
        return None
    return min(last.values())


def summarize(out_dir, cells):
    """Writes ``summary.json`` and ``curves.png``; returns the summary and the comparisons.

    Each cell's final return is taken at its own last evaluation; the comparison between
    the penalties of a task is taken at the largest step every one of them was evaluated
    at (:func:`common_eval_step`), and says so when that is short of a cell's own.
    """
    rows = [r for r in read_rows(out_dir) if None not in r.values()]  # drop a torn last line
    finals = final_returns(rows)
    summary, by_env = [], {}
    for _, env, pen, kern in cells:
        f = finals.get((env, pen, kern))
        if f is None:
            continue
        mean, half = stats.mean_ci95(f["eval"])
        tmean, thalf = stats.mean_ci95(f["train"])
        summary.append({
            "env": env, "penalty": pen, "kernel": kern, "seeds": f["seeds"], "steps": f["steps"],
            "final_return_mean": mean, "final_return_ci95": half,
            "final_return_step": f["eval_step"],
            "final_return_per_seed": f["eval"],
            "final_train_return_mean": tmean, "final_train_return_ci95": thalf,
        })  # fmt: skip
        if np.isfinite(f["eval"]).any():  # a cell not evaluated yet has nothing to compare
            by_env.setdefault(env, {})[(pen, kern)] = f["steps"]
    comparisons = {}
    for env, d in by_env.items():
        if len(d) < 2:
            continue
        env_rows = [r for r in rows if r["env"] == env and (r["penalty"], r["kernel"]) in d]
        step = common_eval_step(env_rows)
        if step is not None:
            env_rows = [r for r in env_rows if int(_f(r["step"])) <= step]
        capped = final_returns(env_rows)
        pens = {}
        for pen, kern in d:
            # One CIM kernel per comparison: the last one listed, as before.
            pens[pen] = capped[(env, pen, kern)]["eval"]
        comp = stats.compare_penalties(pens)
        comp["step"] = step
        sentence = stats.describe_comparison(env, comp)
        if step is not None and any(steps > step for steps in d.values()):
            sentence = sentence[:-1] + f" (compared at {step:,} steps, the common budget)."
        comp["sentence"] = sentence
        comparisons[env] = comp
    for s in summary:
        if s["env"] in comparisons:
            s["task_comparison"] = comparisons[s["env"]]
    with open(os.path.join(out_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    if rows:
        plot_curves(rows, os.path.join(out_dir, "curves.png"))
        if any(r.get("episodes") not in (None, "") for r in rows) and sweep_gym is not None:
            sweep_gym.extra_plots(rows, out_dir)
    return summary, comparisons


def print_table(summary, comparisons, out_dir):
    head = f"{'env':<28} {'penalty':<8} {'kernel':<13} {'seeds':>5} {'steps':>10}  final return"
    print("\n" + head + "\n" + "-" * len(head))
    for s in summary:
        ci = "" if np.isnan(s["final_return_ci95"]) else f" ± {s['final_return_ci95']:.1f}"
        print(f"{s['env']:<28} {s['penalty']:<8} {s['kernel']:<13} {len(s['seeds']):>5} "
              f"{s['steps']:>10}  {s['final_return_mean']:.1f}{ci}")  # fmt: skip
    for c in comparisons.values():
        print(c["sentence"])
    print(f"\nresults in {out_dir}/ (metrics.csv, summary.json, curves.png)")


def main(argv=None):
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv
    no_flags = not argv
    if no_flags and args.total_steps is None:
        args.total_steps = 500_000
    try:
        cells = make_cells(args)
        out_dir = prepare_out_dir(args)
    except (ValueError, FileExistsError, FileNotFoundError) as e:
        parser.error(str(e))
    print(f"sweep: {len(cells)} runs x {args.seeds} seeds -> {out_dir}")
    try:
        for kind, env, pen, kern in cells:
            if kind == "brax":
                run_brax_cell(args, env, pen, kern, out_dir)
            else:
                sweep_gym.run_cell(args, env, pen, kern, out_dir)
    except KeyboardInterrupt:
        print(f"stopped; continue with: python -m experiments.sweep {' '.join(argv)}"
              f"{'' if args.resume else ' --resume'} --out {out_dir}")  # fmt: skip
        summary, comparisons = summarize(out_dir, cells)
        return 130
    summary, comparisons = summarize(out_dir, cells)
    print_table(summary, comparisons, out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
