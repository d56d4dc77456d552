"""``python -m experiments.sweep --track --tensorboard``: W&B (offline) gets one run per seed
with the whole resolved config, TensorBoard the hyper-parameters; read back from the files."""

from __future__ import annotations

import contextlib
import glob
import io
import json
import os
import struct

import pytest

from cimppo_jax.runs.dashboards import wandb_run_id
from experiments import sweep


def wandb_records(path):
    """The records of an offline ``run-<id>.wandb`` file (LevelDB log format: 32 KiB blocks
    of chunks, each with a 7-byte header; the file starts with a 7-byte W&B header)."""
    from wandb.proto import wandb_internal_pb2

    data, i, block, buf = open(path, "rb").read(), 7, 32768, b""
    assert data[:4] == b":W&B"
    while i + 7 <= len(data):
        left = block - i % block
        if left < 7:  # a block's tail too short for a header is padding
            i += left
            continue
        _, n, kind = struct.unpack("<IHB", data[i : i + 7])
        buf += data[i + 7 : i + 7 + n]
        i += 7 + n
        if kind in (1, 4):  # FULL or LAST: a record is complete
            record = wandb_internal_pb2.Record()
            record.ParseFromString(buf)
            buf = b""
            yield record


def offline_runs(out):
    """``{run id: (run record, config, history steps)}`` of the offline runs under ``out``."""
    runs = {}
    for path in glob.glob(str(out / "wandb" / "offline-run-*" / "run-*.wandb")):
        run, steps = None, []
        for record in wandb_records(path):
            kind = record.WhichOneof("record_type")
            if kind == "run":
                run = record.run
            elif kind == "history":
                steps.append(int(record.history.step.num))
        config = {c.key: json.loads(c.value_json) for c in run.config.update}
        runs[run.run_id] = (run, config, steps)
    return runs


def test_track_and_tensorboard_record_the_whole_config(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    pytest.importorskip("tensorboardX")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    out = tmp_path / "sweep"
    argv = [
        *("--env", "Pendulum-v1", "--penalty", "clip", "--seeds", "2", "--preset", "paper"),
        *("--total-steps", "256", "--chunk-updates", "4", "--eval-episodes", "1"),
        *("--actor-lr", "1e-3", "--no-progress", "--out", str(out)),
        *("--track", "--wandb-project", "cimppo-test", "--wandb-entity", "me", "--tensorboard"),
    ]
    with contextlib.redirect_stdout(io.StringIO()):
        assert sweep.main(argv) == 0
    (cell,) = json.loads((out / "config.json").read_text())["cells"]
    runs = offline_runs(out)
    assert len(runs) == 2  # one W&B run per seed
    by_seed = {config["seed"]: (run, config, steps) for run, config, steps in runs.values()}
    assert sorted(by_seed) == [0, 1]
    spec = sweep.parse_spec(argv)
    for seed, (run, config, steps) in by_seed.items():
        assert run.project == "cimppo-test" and run.entity == "me"
        assert run.run_group == cell["name"] and run.display_name == f"{cell['name']}_seed{seed}"
        assert config["config"] == cell["config"]  # the resolved config, as config.json has it
        assert config["config"]["hparams"]["actor_lr"] == 1e-3
        assert config["sweep"] == json.loads(json.dumps(spec.comparable()))
        for k in ("env", "penalty", "kernel", "kind"):  # the cell's ids
            assert config[k] == cell[k]
        assert config["run"] == cell["name"]
        c = cell["config"]
        updates = c["total_steps"] // (c["num_envs"] * c["unroll_length"])
        assert steps == list(range(1, updates + 1))  # every update, at its number
    again = sweep.track_of(spec, sweep.make_cells(spec)[0], out)  # what a resume would use
    ids = {k: cell[k] for k in ("env", "penalty", "kernel")}
    assert {wandb_run_id(again["id_base"], ids, s, {}) for s in (0, 1)} == set(runs)
    for seed in (0, 1):  # TensorBoard: the same record as hyper-parameters and as text
        hparams, text = tensorboard_config(out / "tensorboard" / cell["name"] / f"seed{seed}")
        assert hparams["seed"] == seed and hparams["run"] == cell["name"]
        assert hparams["config.hparams.actor_lr"] == pytest.approx(1e-3)
        assert hparams["config.ppo.network.actor_widths"] == json.dumps(
            cell["config"]["ppo"]["network"]["actor_widths"]
        )
        assert hparams["sweep.preset"] == "paper"
        assert json.loads(text.strip("`\n"))["config"] == cell["config"]


def tensorboard_config(run_dir):
    """The hyper-parameters (HParams plugin) and the ``config`` text of ``run_dir``."""
    from tensorboardX.proto import event_pb2, plugin_hparams_pb2

    hparams, text = {}, None
    for path in sorted(glob.glob(os.path.join(run_dir, "events.*"))):
        data, i = open(path, "rb").read(), 0
        while i < len(data):  # TFRecord: length, its CRC, the record, its CRC
            (n,) = struct.unpack("<Q", data[i : i + 8])
            event = event_pb2.Event.FromString(data[i + 12 : i + 12 + n])
            i += 12 + n + 4
            for v in event.summary.value:
                if v.tag == "_hparams_/session_start_info":
                    info = plugin_hparams_pb2.HParamsPluginData.FromString(
                        v.metadata.plugin_data.content
                    ).session_start_info
                    for k, h in info.hparams.items():
                        hparams[k] = getattr(h, h.WhichOneof("kind"))
                elif v.tag.startswith("config"):
                    text = v.tensor.string_val[0].decode()
    return hparams, text
