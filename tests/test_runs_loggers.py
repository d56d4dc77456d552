"""Loggers: columns from the rows, atomic widening, torn last lines, strict JSON, dashboards."""

from __future__ import annotations

import glob
import json
import os
import shutil
import struct

import pytest

from cimppo_jax.runs import (
    CSVLogger,
    JSONLLogger,
    Logger,
    TensorBoardLogger,
    WandbLogger,
    default_loggers,
    read_jsonl,
    read_rows,
    rows_from_chunk,
)
from cimppo_jax.runs.dashboards import wandb_run_id

IDS_A = {"task": "walk", "variant": "a"}
IDS_B = {"task": "walk", "variant": "b"}


def chunk(ids, first_update, k=2, seeds=(0, 1), **metrics):
    """Rows of ``k`` updates: ``loss`` = update + seed / 10 and any constant ``metrics``."""
    loss = [[first_update + u + 1 + s / 10 for u in range(k)] for s in seeds]
    extra = {m: [[v] * k for _ in seeds] for m, v in metrics.items()}
    return rows_from_chunk({"loss": loss, **extra}, seeds, first_update, ids)


def as_strings(rows, columns):
    return [{c: "" if r.get(c) is None else str(r.get(c)) for c in columns} for r in rows]


def test_loggers_follow_the_protocol(tmp_path):
    for logger in default_loggers(tmp_path):
        assert isinstance(logger, Logger)


def test_csv_columns_come_from_the_rows_and_widen_atomically(tmp_path):
    path = tmp_path / "metrics.csv"
    log = CSVLogger(path)
    first = chunk(IDS_A, 0, ret=float("nan"))
    log.write(first)
    assert open(path).readline() == "task,variant,seed,update,loss,ret\n"
    later = chunk(IDS_B, 0, beta=0.5)  # another run brings a column the header lacks
    log.write(later)
    columns = ["task", "variant", "seed", "update", "loss", "ret", "beta"]
    assert open(path).readline().strip().split(",") == columns
    rows = read_rows(path)
    assert rows == as_strings(first + later, columns)
    assert rows[0]["ret"] == "" and rows[0]["beta"] == "" and rows[-1]["beta"] == "0.5"
    assert not os.path.exists(f"{path}.tmp")
    # a resume that drops rows keeps the widened header
    assert log.truncate(IDS_B, 1) == 2
    assert read_rows(path) == as_strings(first + later[:2], columns)


def test_jsonl_is_strict_json(tmp_path):
    path = tmp_path / "metrics.jsonl"
    JSONLLogger(path).write(chunk(IDS_A, 0, ret=float("inf"), low=float("-inf")))
    text = path.read_text()
    rows = [
        json.loads(line, parse_constant=lambda c: pytest.fail(f"bare {c}"))
        for line in text.splitlines()
    ]
    assert len(rows) == 4 and all(r["ret"] is None and r["low"] is None for r in rows)
    assert read_jsonl(path) == rows


FILE_LOGGERS = [(CSVLogger, "m.csv", read_rows), (JSONLLogger, "m.jsonl", read_jsonl)]


def _two_runs(tmp_path, logger_cls, name):
    """A file with run A's updates 1-4 and run B's updates 1-2 (B last)."""
    path = tmp_path / name
    log = logger_cls(path)
    log.write(chunk(IDS_A, 0) + chunk(IDS_A, 2))
    log.write(chunk(IDS_B, 0))
    return path, path.read_bytes()


@pytest.mark.parametrize("logger_cls,name,read", FILE_LOGGERS)
def test_torn_last_line_at_every_byte(tmp_path, logger_cls, name, read):
    path, data = _two_runs(tmp_path, logger_cls, name)
    complete = read(path)
    last_start = data.rstrip(b"\n").rfind(b"\n") + 1
    torn_dir = tmp_path / "torn"
    torn_dir.mkdir()
    for cut in range(last_start + 1, len(data)):  # inside every cell of the last row
        torn = torn_dir / f"{cut}-{name}"
        torn.write_bytes(data[:cut])
        assert read(torn) == complete[:-1], cut  # the reader drops the torn row
        log = logger_cls(torn)
        with pytest.warns(UserWarning, match="torn last line"):
            dropped = log.truncate(IDS_A, 2)  # a resume of run A from update 2
        assert dropped == 4, cut
        assert read(torn) == complete[:4] + complete[8:-1], cut
        log.write(chunk(IDS_A, 2))  # the resumed run writes its rows again
        rows = read(torn)
        assert rows == complete[:4] + complete[8:-1] + complete[4:8], cut
        assert torn.read_bytes().endswith(b"\n")
    # a tear right after a whole row drops nothing
    shutil.copy(path, torn_dir / name)
    assert logger_cls(torn_dir / name).truncate(IDS_B, 2) == 0


@pytest.mark.parametrize("logger_cls,name,read", FILE_LOGGERS)
def test_write_after_a_torn_line_never_glues(tmp_path, logger_cls, name, read):
    # a run killed before its first checkpoint, then started again: no truncate comes first
    path, data = _two_runs(tmp_path, logger_cls, name)
    complete = read(path)
    path.write_bytes(data[:-5])
    log = logger_cls(path)
    with pytest.warns(UserWarning, match="torn last line"):
        log.write(chunk(IDS_B, 1, k=1))
    assert read(path) == complete[:-1] + complete[-2:]  # the torn row, then both again


def test_csv_with_a_torn_header_starts_again(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("task,vari")
    with pytest.warns(UserWarning, match="torn"):
        CSVLogger(path).write(chunk(IDS_A, 0))
    assert read_rows(path) == as_strings(
        chunk(IDS_A, 0), ["task", "variant", "seed", "update", "loss"]
    )


def test_readers_tolerate_missing_files(tmp_path):
    assert read_rows(tmp_path / "none.csv") == [] and read_jsonl(tmp_path / "none.jsonl") == []
    assert CSVLogger(tmp_path / "none.csv").truncate(IDS_A, 0) == 0
    assert JSONLLogger(tmp_path / "none.jsonl").truncate(IDS_A, 0) == 0


def _events(run_dir):
    """``(step, tag or "START", value)`` of every scalar event in ``run_dir``, in file order."""
    from tensorboardX.proto import event_pb2

    out = []
    for path in sorted(glob.glob(os.path.join(run_dir, "events.*"))):
        data, i = open(path, "rb").read(), 0
        while i < len(data):  # TFRecord: length, its CRC, the record, its CRC
            (n,) = struct.unpack("<Q", data[i : i + 8])
            event = event_pb2.Event.FromString(data[i + 12 : i + 12 + n])
            i += 12 + n + 4
            if event.HasField("session_log"):
                out.append((event.step, "START", None))
            scalars = [v for v in event.summary.value if v.WhichOneof("value") == "simple_value"]
            out += [(event.step, v.tag, round(v.simple_value, 3)) for v in scalars]
    return out


def test_tensorboard_logger_writes_and_purges(tmp_path):
    pytest.importorskip("tensorboardX")
    log = TensorBoardLogger(tmp_path)
    log.write(chunk(IDS_A, 0) + chunk(IDS_A, 2))
    log.close()
    seed1 = tmp_path / "walk_a" / "seed1"
    assert _events(seed1) == [
        (1, "loss", 1.1),
        (2, "loss", 2.1),
        (3, "loss", 3.1),
        (4, "loss", 4.1),
    ]
    log = TensorBoardLogger(tmp_path)  # a resume from update 2
    assert log.truncate(IDS_A, 2) == 0
    log.write(chunk(IDS_A, 2, k=1))
    log.close()
    # TensorBoard hides the events at and past a START's step that came before it
    assert _events(seed1)[4:] == [(3, "START", None), (3, "loss", 3.1)]


def _hparams(run_dir):
    """The hyper-parameters (HParams plugin) and the ``config`` text in ``run_dir``'s events."""
    from tensorboardX.proto import event_pb2, plugin_hparams_pb2

    hparams, text = {}, None
    for path in sorted(glob.glob(os.path.join(run_dir, "events.*"))):
        data, i = open(path, "rb").read(), 0
        while i < len(data):
            (n,) = struct.unpack("<Q", data[i : i + 8])
            event = event_pb2.Event.FromString(data[i + 12 : i + 12 + n])
            i += 12 + n + 4
            for v in event.summary.value:
                if v.tag == "_hparams_/session_start_info":
                    content = plugin_hparams_pb2.HParamsPluginData.FromString(
                        v.metadata.plugin_data.content
                    )
                    for k, h in content.session_start_info.hparams.items():
                        hparams[k] = getattr(h, h.WhichOneof("kind"))
                elif v.tag.startswith("config"):
                    text = v.tensor.string_val[0].decode()
    return hparams, text


def test_tensorboard_logger_a_directory_per_row_with_its_config(tmp_path):
    pytest.importorskip("tensorboardX")

    def config(ids, seed, point):
        return {"run": "walk_a", "config": {"lr": 0.1 * (seed + 1), "widths": [8, 8]}}

    log = TensorBoardLogger(tmp_path, config=config, grid=["alpha"])
    log.write(chunk(IDS_A, 0, alpha=0.5) + chunk(IDS_A, 0, alpha=2.0))
    log.close()
    rows = sorted(os.listdir(tmp_path / "walk_a"))
    assert rows == ["seed0,alpha=0.5", "seed0,alpha=2", "seed1,alpha=0.5", "seed1,alpha=2"]
    hparams, text = _hparams(tmp_path / "walk_a" / "seed1,alpha=2")
    assert hparams == {
        "task": "walk",
        "variant": "a",
        "seed": 1.0,
        "alpha": 2.0,
        "run": "walk_a",
        "config.lr": 0.2,
        "config.widths": "[8, 8]",
    }
    assert json.loads(text.strip("`\n"))["config"] == {"lr": 0.2, "widths": [8, 8]}
    log = TensorBoardLogger(tmp_path, config=config, grid=["alpha"])  # a resume: no second copy
    log.truncate(IDS_A, 1)
    log.write(chunk(IDS_A, 1, k=1, alpha=2.0))
    log.close()
    assert len(glob.glob(str(tmp_path / "walk_a" / "seed1,alpha=2" / "events.*"))) == 2
    assert _hparams(tmp_path / "walk_a" / "seed1,alpha=2")[0]["seed"] == 1.0


def test_wandb_logger_offline_one_run_per_row(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    track = {"project": "cimppo-test", "id_base": "out-a", "config": {"lr": float("nan")}}
    (logger,) = [g for g in default_loggers(tmp_path, track=track) if isinstance(g, WandbLogger)]
    logger.write(chunk(IDS_A, 0) + chunk(IDS_B, 0, seeds=(0,)))
    logger.write(chunk(IDS_A, 2, k=1))
    runs = dict(logger.runs)
    assert sorted(runs) == [("walk_a", "seed0"), ("walk_a", "seed1"), ("walk_b", "seed0")]
    run = runs[("walk_a", "seed1")]
    assert run.name == "walk_a_seed1" and run.group == "walk_a"
    assert dict(run.config) == {"task": "walk", "variant": "a", "seed": 1, "lr": None}
    assert run.id == wandb_run_id("out-a", IDS_A, 1, {})
    assert len({r.id for r in runs.values()}) == 3
    logger.close()
    assert logger.runs == {}
    dirs = glob.glob(str(tmp_path / "wandb" / "offline-run-*"))
    assert sorted(d.rsplit("-", 1)[1] for d in dirs) == sorted(r.id for r in runs.values())
    # A resume: the same ids again, resumed; grid points are rows of their own.
    resumed = WandbLogger(dir=tmp_path, id_base="out-a", resume=True, grid=["alpha"])
    resumed.write(chunk(IDS_A, 3, k=1, seeds=(1,)) + chunk(IDS_A, 3, k=1, seeds=(1,), alpha=2.0))
    assert resumed.runs[("walk_a", "seed1")].id == run.id
    point = resumed.runs[("walk_a", "seed1,alpha=2")]
    assert point.id != run.id and point.config["alpha"] == 2.0
    resumed.close()
    with pytest.raises(ValueError, match="invalid wandb mode 'cloud'"):
        WandbLogger(mode="cloud")
    with pytest.raises(ValueError, match="track must be None"):
        default_loggers(tmp_path, track=3)
