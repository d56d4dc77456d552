"""The sweep's command line: flags (generated from the config fields) -> a SweepSpec -> a run."""

from __future__ import annotations

import argparse
import os
import re
import sys
import types
import typing
from collections.abc import Sequence

from cimppo_jax import analysis
from cimppo_jax.brax.trainer import PHYSICS_BACKENDS
from cimppo_jax.divergences.kernels import KERNELS, SIGMA_RULES
from cimppo_jax.gym.envs import VECTOR_MODES
from cimppo_jax.penalties import PAPER_PENALTIES
from cimppo_jax.penalties.cim import CIM_VARIANTS, DEFAULT_CIM_VARIANT
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.penalties.labels import labels
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.runs.configio import field_docs
from cimppo_jax.runs.loop import check_checkpoint_interval
from cimppo_jax.runs.watchdog import (
    DEFAULT_STALL_FACTOR,
    DEFAULT_STALL_TIMEOUT,
    STALL_EXIT_CODE,
    STALL_MIN_SECONDS,
    stall_timeout_type,
)
from cimppo_jax.sweep.plan import DEFAULT_BRAX_KERNEL
from cimppo_jax.sweep.runner import run_sweep
from cimppo_jax.sweep.spec import (
    CHECKPOINT_INTERVAL,
    SweepSpec,
    flag_name,
    hyperparam_flags,
    static_flags,
)
from cimppo_jax.trainers import TRAINERS
from experiments.xla_cache import enable_compilation_cache

#: Env steps per run of ``--budget quick`` (the default): a few minutes a run here.
QUICK_STEPS = 500_000
#: The budgets a run can name; ``--total-steps`` names one exactly.
BUDGETS = ("quick", "full")

#: The usage line of --help and of an error: the common flags (all of them: --help).
USAGE = (
    "%(prog)s [--env ENV ...] [--penalty PENALTY ...]\n"
    "       [--kernel KERNEL ...] [--seeds N] [--total-steps N] [--budget B]\n"
    "       [--out DIR] [--resume] [more flags below]"
)

EPILOG = """examples:
  python -m experiments.sweep                                  # the main job
  python -m experiments.sweep --penalty cim --kernel biweight  # the design card
  python -m experiments.sweep --penalty cim --alpha 0.1 1 10   # 3 grid points

compiled XLA programs are cached in ~/.cache/cimppo-jax/xla, so a second run compiles
nothing again (CIMPPO_XLA_CACHE=DIR elsewhere, CIMPPO_XLA_CACHE=off: no cache)
"""


def checkpoint_interval_type(text: str) -> float:
    """``--checkpoint-interval``'s argparse type: seconds >= 0, a one-line error if not."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    try:
        check_checkpoint_interval(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be seconds (a number >= 0), got {text!r}") from None
    return value


def _none_or(kind):
    # "none" stays a word: a flag's None means "not given, the preset's".
    def parse(text: str):
        return "none" if text.lower() == "none" else kind(text)

    parse.__name__ = f"{kind.__name__} or none"
    return parse


def _argument_of(hint) -> dict:
    """argparse keywords for a static field's type hint."""
    if hint is bool:
        return {"action": argparse.BooleanOptionalAction}
    args = typing.get_args(hint)
    if isinstance(hint, types.UnionType) and type(None) in args:
        (kind,) = [a for a in args if a is not type(None)]
        return {"type": _none_or(kind), "metavar": f"{kind.__name__.upper()}|none"}
    if typing.get_origin(hint) in (Sequence, tuple, list):
        return {"type": args[0], "nargs": "+", "metavar": args[0].__name__.upper()}
    return {"type": hint, "metavar": hint.__name__.upper()}


def _plain_text(doc: str) -> str:
    # Sphinx roles and literals read badly in --help; argparse formats '%'.
    doc = re.sub(r":\w+:`~?([^`]+)`", r"\1", doc).replace("``", "")
    return doc.rstrip(".").replace("%", "%%")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m experiments.sweep",
        usage=USAGE,
        description="Train PPO variants (clip, kl, cim) over tasks and seeds.\n\n"
        "A flag not given keeps the preset's value; a hyper-parameter given several\n"
        "values is swept as a grid (all points in one compiled program).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,  # a prefix is an error, not another flag (--device is not --devices)
    )
    # --help shows the groups in this order, the common ones first; within a group, the
    # flags in the order they are added below.
    task = p.add_argument_group("task, budget and seeds")
    pen = p.add_argument_group("penalty")
    out = p.add_argument_group("output and tracking")
    hyper = p.add_argument_group("PPO hyper-parameters (several values: a grid)")
    ppo = p.add_argument_group("PPO and rollout settings (one value each)")
    nets = p.add_argument_group("networks (one value each)")
    evals = p.add_argument_group("evaluation and checkpoints")
    devices = p.add_argument_group("backends and devices")
    groups = {PenaltyConfig: pen, NetworkConfig: nets}
    task.add_argument(
        "--env",
        nargs="+",
        default=["inverted_pendulum"],
        help="Brax env names, MuJoCo Playground envs (e.g. CartpoleSwingup; "
        "playground:NAME where a Brax env has the name; pip install -e '.[playground]') "
        "and/or Gymnasium tasks (e.g. Pendulum-v1, LunarLanderContinuous-v2); "
        "'paper' = the paper's four tasks",
    )
    pen.add_argument(
        "--penalty",
        nargs="+",
        default=["all"],
        help=f"one or more of {list(labels())} (cimppo_jax.penalties.labels), or 'all' (the "
        f"paper's {list(PAPER_PENALTIES)})",
    )
    pen.add_argument(
        "--kernel",
        nargs="+",
        default=None,
        help=f"CIM kernel(s) from {list(KERNELS)}; default: the paper's kernel "
        f"for Box2D tasks, {DEFAULT_BRAX_KERNEL} for Brax",
    )
    task.add_argument("--seeds", type=int, default=2, help="number of seeds (S, S+1, ..., S+N-1)")
    task.add_argument(
        "--seed", "--seed-offset", dest="seed_offset", type=int, default=0, help="first seed S"
    )
    task.add_argument(
        "--total-steps",
        type=int,
        default=None,
        help="env steps per run, at least one update (default: --budget's)",
    )
    task.add_argument(
        "--budget",
        default="quick",
        choices=list(BUDGETS),
        help=f"without --total-steps: quick ({QUICK_STEPS:,} env steps per run, whatever "
        "other flags are given) or full (each task preset's own budget, e.g. 2M for "
        "inverted_pendulum, 5M for BipedalWalker-v3)",
    )
    task.add_argument(
        "--preset",
        default="tuned",
        choices=["tuned", "paper"],
        help="hyper-parameter preset of the Box2D tasks",
    )
    task.add_argument(
        "--backend",
        default="auto",
        choices=["auto", *TRAINERS],  # read when the parser is built: a registered trainer too
        help="the trainer: auto (Brax envs fused, Gymnasium tasks on the host adapter), "
        "brax, gym, or envpool (the Gymnasium tasks fused on envpool's C++ ports; "
        'pip install -e ".[envpool]")',
    )
    task.add_argument(
        "--config",
        default=None,
        metavar="PATH",
        help="rerun a recorded sweep: its config.json (or its directory) gives every flag's "
        "default, the flags given here go on top (--out is never taken from it)",
    )
    out.add_argument("--out", default=None, help="output directory (default: runs/sweep-<time>)")
    out.add_argument("--resume", action="store_true", help="continue the run in --out")
    size_rule = (
        "the preset's minibatch count is kept (a full-batch preset stays full-batch) "
        "unless --num-minibatches is given; it must divide num-envs x unroll-length"
    )
    ppo.add_argument(
        "--num-envs", type=int, default=None, help=f"override the preset's env count; {size_rule}"
    )
    ppo.add_argument(
        "--unroll-length",
        type=int,
        default=None,
        help=f"override the preset's unroll length; {size_rule}",
    )
    ppo.add_argument(
        "--num-minibatches",
        type=int,
        default=None,
        help="override the preset's minibatches per epoch",
    )
    devices.add_argument(
        "--brax-backend",
        default=None,
        choices=list(PHYSICS_BACKENDS),
        help="Brax physics backend (default: the preset's, cimppo_jax/brax/presets.py)",
    )
    devices.add_argument(
        "--separate-programs",
        action="store_true",
        help="Brax: compile every penalty's program on its own (default: the penalties of "
        "a task train one switched penalty, compiled once: cimppo_jax.penalties.switch)",
    )
    devices.add_argument(
        "--env-block",
        type=int,
        default=None,
        help="Brax: the most env rows one physics call steps, seeds included (default: the "
        "measured size for the platform, cimppo_jax/brax/blocking.py; 0: unblocked)",
    )
    pen.add_argument(
        "--cim-variant",
        default=DEFAULT_CIM_VARIANT,
        choices=list(CIM_VARIANTS),
        help="the CIM form --penalty cim runs (default %(default)s), with the label its runs "
        "get: "
        + ", ".join(f"{lb.variant} -> {n}" for n, lb in labels().items() if lb.variant)
        + " (each described in cimppo_jax.penalties.cim; the label also works as --penalty); "
        "--kernel, --alpha, --sigma, --squared, --estimator override its fields",
    )
    pen.add_argument("--sigma-rule", default="fixed", choices=list(SIGMA_RULES))
    pen.add_argument(
        "--estimator", default=None, choices=["params", "samples"], help="(default: the variant's)"
    )
    pen.add_argument(
        "--squared",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="penalise CIM^2 (default: the variant's)",
    )
    evals.add_argument(
        "--chunk-updates",
        type=int,
        default=None,
        help="updates per compiled call / checkpoint (default: about 1%% of the run)",
    )
    evals.add_argument(
        "--eval-every",
        type=int,
        default=None,
        help="deterministic evaluation every N updates (default: about 5 per run)",
    )
    evals.add_argument(
        "--num-eval-envs",
        type=int,
        default=16,
        help="episodes per deterministic evaluation (Brax tasks)",
    )
    out.add_argument(
        "--logger",
        nargs="+",
        default=None,
        metavar="NAME",
        help="also log to these registered loggers (cimppo_jax.runs.loggers.LOGGERS; "
        "register_logger adds one)",
    )
    out.add_argument(
        "--tensorboard",
        action="store_true",
        help="also log to TensorBoard (<out>/tensorboard/<run>/seed<k>), with each run's "
        "resolved config as hyper-parameters and as text",
    )
    out.add_argument(
        "--track",
        nargs="?",
        const=True,
        default=False,
        metavar="PROJECT",
        help="also log to Weights & Biases: one W&B run per seed (and grid point) with the "
        "whole resolved config, grouped by run; --track PROJECT is --track --wandb-project "
        "PROJECT (pip install 'cimppo-jax[track]'; WANDB_MODE=offline works without an "
        "account)",
    )
    out.add_argument(
        "--wandb-project",
        default=None,
        metavar="NAME",
        help="with --track: the W&B project (default: $WANDB_PROJECT, else cimppo-jax)",
    )
    out.add_argument(
        "--wandb-entity",
        default=None,
        metavar="NAME",
        help="with --track: the W&B entity, a user or team (default: W&B's default)",
    )
    devices.add_argument(
        "--devices",
        type=int,
        default=None,
        help="Brax: devices of the mesh to train on (default: all local devices)",
    )
    devices.add_argument(
        "--placement",
        default="envs",
        choices=["envs", "seeds"],
        help="Brax, several devices: split each run's envs, or the seeds, over them",
    )
    out.add_argument("--no-progress", action="store_true", help="no progress bars")
    out.add_argument(
        "--stall-timeout",
        type=stall_timeout_type,
        default=DEFAULT_STALL_TIMEOUT,
        metavar="SECONDS|off",
        help="the stall watchdog's floor: the start, a chunk that compiles or a checkpoint "
        "that makes no progress for this long (a later chunk: --stall-factor times its "
        "expected time) stops the run with every thread's stack in <out>/stall-<time>.txt "
        f"and exit status {STALL_EXIT_CODE}; --resume continues it (default %(default)g s; "
        "off: no watchdog)",
    )
    out.add_argument(
        "--checkpoint-interval",
        type=checkpoint_interval_type,
        default=CHECKPOINT_INTERVAL,
        metavar="SECONDS",
        help="at least this long between two checkpoints of a run (the end, a stop and a "
        "signal always save; 0: every chunk; default %(default)g s)",
    )
    out.add_argument(
        "--stall-factor",
        type=float,
        default=DEFAULT_STALL_FACTOR,
        metavar="K",
        help="a chunk may take K times its expected time (the rate measured so far in the "
        f"run), at least {STALL_MIN_SECONDS:g} s, before it is a stall (default %(default)g)",
    )
    out.add_argument(
        "--video",
        action="store_true",
        help="record one deterministic episode of each run's first row at the end: "
        "Gymnasium tasks as a GIF, Brax envs as an HTML replay, in <out>/videos/",
    )
    for name, cls, _ in hyperparam_flags():
        doc = field_docs(cls).get(name, f"{cls.__name__}.{name}")
        groups.get(cls, hyper).add_argument(
            flag_name(name),
            type=float,
            nargs="+",
            default=None,
            metavar="X",
            help=f"{_plain_text(doc)} ({cls.__name__}.{name}; several values: a grid)",
        )
    for name, cls, _, hint in static_flags():
        doc = field_docs(cls).get(name, f"{cls.__name__}.{name}")
        groups.get(cls, ppo).add_argument(
            flag_name(name),
            default=None,
            help=f"{_plain_text(doc)} ({cls.__name__}.{name})",
            **_argument_of(hint),
        )
    devices.add_argument(
        "--gym-vector",
        default="sync",
        choices=list(VECTOR_MODES),
        help="step the Gymnasium envs in this process (sync) or in worker processes (async)",
    )
    evals.add_argument(
        "--eval-episodes",
        type=int,
        default=10,
        help="deterministic episodes per evaluation and seed (Gymnasium tasks)",
    )
    return p


def _recorded_flags(path: str) -> dict:
    """The flags of the sweep recorded at ``path`` (a ``config.json`` or its directory)."""
    record = analysis.load_record(os.path.dirname(path) if path.endswith(".json") else path)
    if "args" not in record or "cells" not in record:
        raise ValueError(f"--config {path!r}: not a sweep's config.json (it has no 'args')")
    return record["args"]


def parse_spec(argv, parser: argparse.ArgumentParser | None = None) -> SweepSpec:
    """The :class:`SweepSpec` of a command line (``--config`` read first, flags on top)."""
    parser = parser or build_parser()
    argv = list(argv)
    known, _ = parser.parse_known_args(argv)
    if known.config is not None:
        parser.set_defaults(**_recorded_flags(known.config))
    flat = vars(parser.parse_args(argv))
    flat.pop("config")
    flat["argv"] = argv
    if flat.pop("budget") == "quick" and flat["total_steps"] is None:
        flat["total_steps"] = QUICK_STEPS
    return SweepSpec.from_flat(flat)


def main(argv=None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        spec = parse_spec(argv, parser)
    except (ValueError, OSError) as e:
        parser.error(str(e))
    enable_compilation_cache()  # a second run of the same sweep compiles nothing again
    return run_sweep(spec, error=parser.error)
