"""Fault injection: stops, torn logs and damaged checkpoints, each resumed and checked.

Example::

    python -m experiments.faults --trials 50 --runner both --out runs/faults

For each runner (``brax``: a tiny inverted_pendulum run of the fused trainer; ``gym``: a
tiny Pendulum-v1 run of the host adapter; both one update per chunk, a checkpoint after
each) it runs one uninterrupted reference and then ``--trials`` trials, each injecting one
fault at a moment drawn from a seeded RNG (the seed is printed):

* ``sigkill``, ``sigterm``, ``sigint``: the signal, sent to a real run in a subprocess
  before its first checkpoint, at a random moment of the run, or while orbax writes a
  checkpoint (a ``*orbax-checkpoint-tmp*`` directory exists);
* ``tear``: a run stops hard right after writing the rows of an update it has not
  checkpointed yet (as a kill mid-write would); the last line of ``metrics.csv`` or
  ``metrics.jsonl`` is then cut at a random byte;
* ``damage``: a run stops cleanly; one file of its latest checkpoint (a data file,
  ``_METADATA``, the JSON metadata, ...) is truncated to a random length or deleted.

Every trial then resumes to the end (``resume=True``, no hand edit) and is checked: the
``(seed, update)`` keys of both log files are contiguous, none missing, none twice, no
glued line; a Brax run's rows equal the reference's bit for bit (every column but ``sps``
and ``wall_time``); a damaged checkpoint that cannot be read is replaced by the one before
with a one-line warning. The table (faults injected, recovered, rows lost, rows
duplicated, per runner and fault kind) is printed and written to ``--out/faults.json``.
"""

from __future__ import annotations

import argparse
import csv
import glob
import io
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import warnings

import jax

import cimppo_jax  # noqa: F401  (first: sets the XLA flags before any computation)
from cimppo_jax.runs import DamagedCheckpointWarning, RunOptions, default_loggers

RUNNERS = ("brax", "gym")
KINDS = ("sigkill", "sigterm", "sigint", "tear", "damage")
SIGNALS = {"sigkill": signal.SIGKILL, "sigterm": signal.SIGTERM, "sigint": signal.SIGINT}
SEEDS = (0, 1)
NUM_UPDATES = {"brax": 16, "gym": 10}
TIMING = ("sps", "wall_time")
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def set_cache(cache_dir) -> None:
    """One persistent compilation cache for the harness and every child it starts."""
    jax.config.update("jax_compilation_cache_dir", os.fspath(cache_dir))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def make_config(runner: str):
    """The tiny config of ``runner`` (seconds to compile, well under a second an update)."""
    from cimppo_jax.penalties.config import PenaltyConfig
    from cimppo_jax.ppo.config import Hyperparams, PPOConfig
    from cimppo_jax.ppo.networks import NetworkConfig

    n = NUM_UPDATES[runner]
    if runner == "brax":
        from cimppo_jax.brax.trainer import TrainConfig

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
    if runner == "gym":
        from cimppo_jax.gym.trainer import GymTrainConfig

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
    raise ValueError(f"unknown runner {runner!r}; valid choices are {list(RUNNERS)}")


def train(runner: str, out_dir, resume=False, stop_after=None, loggers=None):
    """One run of ``runner``'s tiny config into ``out_dir`` (a chunk and a checkpoint an
    update, an evaluation every 4 updates)."""
    options = RunOptions(chunk_updates=1, eval_every=4, stop_after=stop_after, progress=False)
    common = dict(out_dir=out_dir, resume=resume, options=options, loggers=loggers)
    if runner == "brax":
        from cimppo_jax.brax.runner import run_brax

        return run_brax(make_config(runner), SEEDS, **common)
    from cimppo_jax.gym.runner import run_gym

    return run_gym(make_config(runner), SEEDS, **common)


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


# ---------------------------------------------------------------------------------------
# What a run left: its log files, read without the library's tolerant readers.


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
        if runner == "brax":
            exact &= plain(rows) == plain(reference[name][0])
    return dict(
        rows_lost=lost,
        rows_duplicated=duplicated,
        rows_glued=glued,
        ordered=ordered,
        exact=exact if runner == "brax" else None,
    )


# ---------------------------------------------------------------------------------------
# The faults.


def child_command(runner: str, out_dir, cache_dir) -> list:
    return [
        sys.executable,
        "-m",
        "experiments.faults",
        "--child",
        runner,
        "--out",
        os.fspath(out_dir),
        "--cache-dir",
        os.fspath(cache_dir),
    ]


MOMENTS = ("startup", "running", "saving")


def inject_signal(runner, kind, out_dir, cache_dir, rng, moment=None, timeout=300) -> dict:
    """Starts a real run in a subprocess and sends it ``kind``'s signal at a random moment
    (of ``moment``, default drawn: before its first checkpoint, while it runs, or while
    it writes a checkpoint)."""
    num = NUM_UPDATES[runner]
    moment = moment or rng.choices(MOMENTS, weights=[1, 3, 3])[0]
    target = rng.randint(1, num - 2)  # the checkpoint after which to strike
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([REPO, os.environ.get("PYTHONPATH", "")]))
    # A child inherits an ignored SIGINT (as in a background job) and Python keeps it
    # ignored; one with a handler here is reset to the default at exec: Ctrl-C again.
    previous = signal.getsignal(signal.SIGINT)
    if previous is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    with open(os.path.join(out_dir, "child.log"), "w") as log:
        t0 = time.monotonic()
        try:
            child = subprocess.Popen(
                child_command(runner, out_dir, cache_dir),
                cwd=REPO,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        finally:
            if previous is signal.SIG_IGN:
                signal.signal(signal.SIGINT, previous)
        info = dict(moment=moment, during_save=False, sent_at_update=None)
        try:
            if moment == "startup":
                time.sleep(rng.uniform(0.0, 3.0))
            else:
                while max(saved_steps(out_dir), default=0) < target:
                    if child.poll() is not None or time.monotonic() - t0 > timeout:
                        break
                    time.sleep(0.005)
                if moment == "running":
                    time.sleep(rng.uniform(0.0, 0.3))
                else:
                    while not saving(out_dir) and child.poll() is None:
                        time.sleep(0.0005)  # a save takes milliseconds
                    info["during_save"] = saving(out_dir)
            info["sent_at_update"] = max(saved_steps(out_dir), default=0)
            info["child_finished_first"] = child.poll() is not None
            if child.poll() is None:
                child.send_signal(SIGNALS[kind])
            child.wait(timeout=timeout)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
    info["returncode"] = child.returncode
    info["tmp_left"] = saving(out_dir)
    return info


class Crash(Exception):
    """Stands for a kill right after the log files got an update's rows."""


class CrashAfter:
    """A logger (last in the list) that stops the run once update ``update`` is logged."""

    def __init__(self, update):
        self.update = update

    def write(self, rows):
        if any(r["update"] == self.update for r in rows):
            raise Crash(f"stopped after logging update {self.update}")

    def truncate(self, ids, after_update):
        return 0

    def close(self):
        pass


def inject_tear(runner, out_dir, rng) -> dict:
    """Rows of update ``m + 1`` logged, its checkpoint not written; then a torn last line."""
    m = rng.randint(1, NUM_UPDATES[runner] - 2)
    try:
        train(runner, out_dir, loggers=[*default_loggers(out_dir), CrashAfter(m + 1)])
    except Crash:
        pass
    name = rng.choice(["metrics.csv", "metrics.jsonl"])
    path = os.path.join(out_dir, name)
    data = open(path, "rb").read()
    start = data.rfind(b"\n", 0, len(data) - 1) + 1  # the last line's first byte
    cut = rng.randint(start, len(data) - 1)  # at least its newline goes
    os.truncate(path, cut)
    return dict(file=name, checkpoint=m, line_bytes=len(data) - start, kept_bytes=cut - start)


def inject_damage(runner, out_dir, rng) -> dict:
    """A clean stop at update ``m``; then one file of checkpoint ``m`` truncated or deleted."""
    m = rng.randint(2, NUM_UPDATES[runner] - 1)
    train(runner, out_dir, stop_after=m)
    step_dir = os.path.join(checkpoint_dir(out_dir), str(m))
    files = sorted(
        os.path.relpath(os.path.join(root, f), step_dir)
        for root, _, names in os.walk(step_dir)
        for f in names
    )
    target = rng.choice(files)
    path = os.path.join(step_dir, target)
    size = os.path.getsize(path)
    if rng.random() < 0.5 or size == 0:
        os.remove(path)
        how = "deleted"
    else:
        os.truncate(path, rng.randint(0, size - 1))
        how = "truncated"
    return dict(checkpoint=m, file=target, how=how, size=size)


def resume(runner, out_dir) -> dict:
    """Resumes the run in ``out_dir`` to the end, recording the library's warnings."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = train(runner, out_dir, resume=True)
    damaged = [str(w.message) for w in caught if issubclass(w.category, DamagedCheckpointWarning)]
    first = result.rows[0]["update"] - 1 if result.rows else result.updates_done
    return dict(
        complete=result.complete,
        resumed_from=first,
        fallback_warnings=damaged,
        warnings=[str(w.message)[:300] for w in caught],
    )


def run_trial(runner, kind, trial_dir, cache_dir, reference, rng) -> dict:
    """One fault of ``kind`` (a signal may name its moment: ``"sigkill@saving"``), the
    resume, and the checks: a JSON-able record."""
    os.makedirs(trial_dir, exist_ok=True)
    t0 = time.monotonic()
    kind, _, moment = kind.partition("@")
    if moment and (kind not in SIGNALS or moment not in MOMENTS):
        raise ValueError(
            f"invalid fault {kind}@{moment}; a moment goes with a signal: {list(SIGNALS)} "
            f"@ {list(MOMENTS)}"
        )
    record = dict(runner=runner, kind=kind)
    if kind in SIGNALS:
        record["fault"] = inject_signal(runner, kind, trial_dir, cache_dir, rng, moment or None)
    elif kind == "tear":
        record["fault"] = inject_tear(runner, trial_dir, rng)
    elif kind == "damage":
        record["fault"] = inject_damage(runner, trial_dir, rng)
    else:
        raise ValueError(f"unknown fault kind {kind!r}; valid choices are {list(KINDS)}")
    # A signal counts once it reached a running child and stopped it (a run that ends
    # normally, returncode 0, was not stopped: nothing was injected).
    fault = record["fault"]
    record["injected"] = not fault.get("child_finished_first", False) and (
        fault.get("returncode", 1) != 0
    )
    try:
        record["resume"] = resume(runner, trial_dir)
    except Exception as e:  # a resume that needs a hand edit: the finding to report
        record["resume"] = dict(complete=False, error=f"{type(e).__name__}: {e}"[:2000])
    record.update(check_logs(runner, trial_dir, reference))
    record["fallback_ok"] = fallback_ok(record)
    record["recovered"] = bool(
        record["resume"].get("complete")
        and record["rows_lost"] == record["rows_duplicated"] == record["rows_glued"] == 0
        and record["ordered"]
        and record["exact"] is not False
        and record["fallback_ok"]
    )
    record["seconds"] = round(time.monotonic() - t0, 2)
    return record


def fallback_ok(record) -> bool:
    """A damaged checkpoint: either it still reads (no warning, resumed from it) or one
    one-line warning and a resume from the step before, the damaged one set aside."""
    res, fault = record["resume"], record["fault"]
    if not res.get("complete"):
        return False
    if record["kind"] != "damage":
        return not res["fallback_warnings"]
    m, warned = fault["checkpoint"], res["fallback_warnings"]
    if not warned:
        return res["resumed_from"] == m
    return (
        len(warned) == 1
        and "\n" not in warned[0]
        and res["resumed_from"] == m - 1
        and f"restored checkpoint {m - 1};" in warned[0]
    )


# ---------------------------------------------------------------------------------------
# The campaign.


def schedule(trials: int, rng, kinds=KINDS) -> list:
    """``trials`` fault kinds: every kind in turn, each round in a random order."""
    out = []
    while len(out) < trials:
        kinds = list(kinds)
        rng.shuffle(kinds)
        out.extend(kinds)
    return out[:trials]


def campaign(
    runner, trials, out_dir, cache_dir, seed, kinds=None, log=print, on_trial=None, among=KINDS
) -> list:
    """The reference run and ``trials`` faults of ``runner`` under ``out_dir/runner``
    (``kinds``: the fault kinds in order, instead of a seeded schedule of ``trials``);
    ``on_trial(records)`` after each trial; ``among``: the kinds the schedule draws."""
    rng = random.Random(f"{seed}-{runner}")
    base = os.path.join(out_dir, runner)
    ref_dir = os.path.join(base, "reference")
    shutil.rmtree(ref_dir, ignore_errors=True)
    t0 = time.monotonic()
    train(runner, ref_dir)
    reference = read_logs(ref_dir)
    log(f"{runner}: reference run in {time.monotonic() - t0:.1f} s")
    records = []
    for i, kind in enumerate(kinds or schedule(trials, rng, among)):
        trial_dir = os.path.join(base, f"trial{i:03d}-{kind.replace('@', '-')}")
        shutil.rmtree(trial_dir, ignore_errors=True)
        record = run_trial(runner, kind, trial_dir, cache_dir, reference, rng)
        record["trial"] = i
        records.append(record)
        log(
            f"{runner} #{i} {kind}: {'recovered' if record['recovered'] else 'NOT RECOVERED'} "
            f"({record['seconds']} s) {json.dumps(record['fault'])}"
        )
        if record["recovered"]:
            shutil.rmtree(trial_dir, ignore_errors=True)  # keep only what failed
        if on_trial is not None:
            on_trial(records)
    return records


def table(records) -> list:
    """One row per runner and fault kind (and a total per runner). ``missed``: signals
    that found the run already finished or did not stop it (not counted as injected);
    the row counts cover every trial."""
    out = []
    for runner in RUNNERS:
        mine = [r for r in records if r["runner"] == runner]
        for kind in [*KINDS, "all"]:
            rs = [r for r in mine if kind in ("all", r["kind"])]
            if not rs:
                continue
            out.append(
                dict(
                    runner=runner,
                    kind=kind,
                    injected=sum(r["injected"] for r in rs),
                    recovered=sum(r["recovered"] and r["injected"] for r in rs),
                    missed=sum(not r["injected"] for r in rs),
                    rows_lost=sum(r["rows_lost"] for r in rs),
                    rows_duplicated=sum(r["rows_duplicated"] for r in rs),
                    rows_glued=sum(r["rows_glued"] for r in rs),
                    during_save=sum(r["fault"].get("during_save", False) for r in rs),
                    fallbacks=sum(bool(r["resume"].get("fallback_warnings")) for r in rs),
                    exact=sum(r["exact"] is True for r in rs) if runner == "brax" else None,
                )
            )
    return out


def format_table(rows) -> str:
    cols = [
        "runner",
        "kind",
        "injected",
        "recovered",
        "missed",
        "rows_lost",
        "rows_duplicated",
        "rows_glued",
        "during_save",
        "fallbacks",
        "exact",
    ]
    cells = [cols] + [["-" if r[c] is None else str(r[c]) for c in cols] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(cols))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        allow_abbrev=False,
        prog="python -m experiments.faults",
        description="Inject stops, torn logs and damaged checkpoints; resume; check.",
    )
    p.add_argument("--trials", type=int, default=10, help="faults per runner (default 10)")
    p.add_argument("--runner", choices=[*RUNNERS, "both"], default="both")
    p.add_argument(
        "--kinds", nargs="+", choices=KINDS, default=list(KINDS), help="fault kinds (default: all)"
    )
    p.add_argument("--out", default=os.path.join("runs", "faults"), help="output directory")
    p.add_argument("--seed", type=int, default=None, help="RNG seed (default: drawn, printed)")
    p.add_argument("--cache-dir", default=None, help="compilation cache (default: OUT/jax-cache)")
    p.add_argument("--child", choices=RUNNERS, default=None, help=argparse.SUPPRESS)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error(f"--trials must be a positive int, got {args.trials}")
    cache_dir = args.cache_dir or os.path.join(args.out, "jax-cache")
    set_cache(cache_dir)
    if args.child:  # one run, to be stopped by the parent
        train(args.child, args.out)
        return 0
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**31)
    runners = RUNNERS if args.runner == "both" else (args.runner,)
    command = "python -m experiments.faults " + " ".join(
        sys.argv[1:] if argv is None else list(argv)
    )
    print(f"faults: seed {seed} (--seed {seed} repeats this campaign)", flush=True)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.monotonic()
    done: list = []
    path = os.path.join(args.out, "faults.json")

    def write(current, finished=False):  # after every trial: a cut-short campaign still counts
        result = dict(
            command=command,
            seed=seed,
            trials_per_runner=args.trials,
            finished=finished,
            seconds=round(time.monotonic() - t0, 1),
            table=table(done + current),
            trials=done + current,
        )
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(result, f, indent=1)
        os.replace(tmp, path)

    for runner in runners:
        done += campaign(
            runner,
            args.trials,
            args.out,
            cache_dir,
            seed,
            log=lambda s: print(s, flush=True),
            on_trial=write,
            among=tuple(args.kinds),
        )
    write([], finished=True)
    records = done
    print("\n" + format_table(table(records)))
    print(f"\n{path}")
    return 0 if all(r["recovered"] for r in records if r["injected"]) else 1


if __name__ == "__main__":
    sys.exit(main())
