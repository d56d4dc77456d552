"""The tiny runs of each runner, and what they left: their log files and checkpoints, read
without the library's tolerant readers, and checked against a reference."""

from __future__ import annotations

import csv
import dataclasses
import glob
import io
import json
import os

import jax

from cimppo_jax.runs import RunOptions
from cimppo_jax.sweep.run import Run

RUNNERS = ("brax", "gym")
KINDS = ("sigkill", "sigterm", "sigint", "tear", "damage", "stall")
SEEDS = (0, 1)
NUM_UPDATES = {"brax": 16, "gym": 10}
TIMING = ("sps", "wall_time")
#: The watchdog's floor in a stall trial's child, seconds: its first chunk loads from the
#: campaign's compilation cache (25 s for Brax on 2 busy cores); a later chunk is allowed
#: the minimum, 60 s.
STALL_TIMEOUT = 120.0
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def set_cache(cache_dir) -> None:
    """One persistent compilation cache for the harness and every child it starts."""
    jax.config.update("jax_compilation_cache_dir", os.fspath(cache_dir))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def _brax_config(n: int):
    from cimppo_jax.brax.trainer import TrainConfig
    from cimppo_jax.ppo.config import Hyperparams, PPOConfig
    from cimppo_jax.ppo.networks import NetworkConfig

    return TrainConfig(
        env="inverted_pendulum",
        num_envs=16,
        unroll_length=8,
        total_steps=16 * 8 * n,
        max_episode_steps=50,
        num_eval_episodes=4,
        ppo=PPOConfig(
            num_minibatches=2,
            num_epochs=1,
            network=NetworkConfig(actor_widths=(32, 32), critic_widths=(32, 32)),
        ),
        hparams=Hyperparams(gamma=0.97, actor_lr=1e-3, critic_lr=1e-3),
    )


def _gym_config(n: int):
    from cimppo_jax.gym.trainer import GymTrainConfig
    from cimppo_jax.penalties.config import PenaltyConfig
    from cimppo_jax.ppo.config import Hyperparams, PPOConfig
    from cimppo_jax.ppo.networks import NetworkConfig

    return GymTrainConfig(
        env="Pendulum-v1",
        num_envs=2,
        unroll_length=32,
        total_steps=64 * n,
        max_episode_steps=50,
        num_eval_episodes=1,
        ppo=PPOConfig(
            num_epochs=2,
            num_minibatches=4,
            normalize_reward=True,
            network=NetworkConfig(actor_widths=(16,), critic_widths=(16,)),
        ),
        hparams=Hyperparams(
            actor_lr=1e-3,
            critic_lr=1e-3,
            gamma=0.9,
            penalty=PenaltyConfig(penalty="cim", kernel="triangular"),
        ),
    )


#: Each runner's tiny config (seconds to compile, well under a second an update), and
#: whether its resumed rows must equal an uninterrupted run's exactly (the host adapter's
#: checkpoint holds no Gymnasium env: a resume restarts them, seeded from the update).
TINY = {"brax": _brax_config, "gym": _gym_config}
EXACT_RESUME = {"brax": True, "gym": False}


def make_config(runner: str):
    """The tiny config of ``runner``."""
    if runner not in TINY:
        raise ValueError(f"unknown runner {runner!r}; valid choices are {list(RUNNERS)}")
    return TINY[runner](NUM_UPDATES[runner])


def train(runner: str, out_dir, resume=False, stop_after=None, loggers=None, stall_timeout=None):
    """One run of ``runner``'s tiny config into ``out_dir`` (a chunk and a checkpoint an
    update, an evaluation every 4 updates; the stall watchdog's floor ``stall_timeout``,
    default the library's)."""
    options = RunOptions(chunk_updates=1, eval_every=4, stop_after=stop_after, progress=False)
    if stall_timeout is not None:
        options = dataclasses.replace(options, stall_timeout=stall_timeout)
    run = Run.of_config(runner, make_config(runner), SEEDS, options)
    return run.train(out_dir, resume=resume, loggers=loggers)


def checkpoint_dir(out_dir) -> str:
    (path,) = glob.glob(os.path.join(out_dir, "checkpoints", "*")) or [None]
    return path


def saved_steps(out_dir) -> list:
    path = checkpoint_dir(out_dir)
    if path is None or not os.path.isdir(path):
        return []
    return sorted(int(n) for n in os.listdir(path) if n.isdigit())


def saving(out_dir) -> bool:
    """Whether orbax is writing a checkpoint now (its temporary directory exists)."""
    path = checkpoint_dir(out_dir)
    try:
        return path is not None and any("orbax-checkpoint-tmp" in n for n in os.listdir(path))
    except FileNotFoundError:
        return False


def read_logs(out_dir) -> dict:
    """``{"csv": (rows, glued), "jsonl": (rows, glued)}``: complete, well-formed rows and
    the count of lines that are not (a wrong number of cells, not JSON, unterminated)."""
    out = {}
    path = os.path.join(out_dir, "metrics.csv")
    data = open(path, "rb").read().decode() if os.path.exists(path) else ""
    glued = 0 if not data or data.endswith("\n") else 1
    records = list(csv.reader(io.StringIO(data[: data.rfind("\n") + 1], newline="")))
    rows = []
    if records:
        header = records[0]
        for rec in records[1:]:
            if len(rec) != len(header):
                glued += 1
            else:
                rows.append(dict(zip(header, rec, strict=True)))
    out["csv"] = (rows, glued)
    path = os.path.join(out_dir, "metrics.jsonl")
    data = open(path, "rb").read().decode() if os.path.exists(path) else ""
    glued = 0 if not data or data.endswith("\n") else 1
    rows = []
    for line in data[: data.rfind("\n") + 1].splitlines():
        try:
            rows.append({k: str(v) for k, v in json.loads(line).items()})
        except (json.JSONDecodeError, AttributeError):
            glued += 1
    out["jsonl"] = (rows, glued)
    return out


def plain(rows) -> list:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def check_logs(runner: str, out_dir, reference) -> dict:
    """Rows lost, duplicated and glued (both files together); ``exact`` for Brax."""
    expected = [(str(s), str(u)) for u in range(1, NUM_UPDATES[runner] + 1) for s in SEEDS]
    lost = duplicated = glued = 0
    ordered, exact = True, True
    for name, (rows, bad) in read_logs(out_dir).items():
        keys = [(r["seed"], r["update"]) for r in rows]
        lost += len(set(expected) - set(keys))
        duplicated += len(keys) - len(set(keys))
        glued += bad
        ordered &= keys == expected
        if EXACT_RESUME[runner]:
            exact &= plain(rows) == plain(reference[name][0])
    return dict(
        rows_lost=lost,
        rows_duplicated=duplicated,
        rows_glued=glued,
        ordered=ordered,
        exact=exact if EXACT_RESUME[runner] else None,
    )
