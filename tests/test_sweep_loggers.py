"""A logger registered in the table (cimppo_jax.runs.loggers.LOGGERS) is reachable from the
sweep's command line: --logger NAME gets every row, with the run's config."""

from __future__ import annotations

import pytest

from cimppo_jax.runs import loggers
from experiments import sweep

ARGV = ["--env", "Pendulum-v1", "--penalty", "clip", "--seeds", "2", "--preset", "paper"]
ARGV += ["--total-steps", "96", "--chunk-updates", "1", "--no-progress", "--eval-episodes", "1"]


class Recorder:
    made: list = []

    def __init__(self, out_dir, config=None, grid=()):
        self.out_dir, self.config, self.rows, self.closed = out_dir, config, [], False
        Recorder.made.append(self)

    def write(self, rows):
        self.rows.extend(rows)

    def truncate(self, ids, after_update):
        return 0

    def close(self):
        self.closed = True


@pytest.fixture
def recorder():
    loggers.register_logger("recorder", Recorder)
    Recorder.made = []
    yield Recorder
    del loggers._LOGGERS["recorder"]


def test_a_registered_logger_gets_every_row_through_the_cli(tmp_path, recorder):
    assert sweep.main([*ARGV, "--logger", "recorder", "--out", str(tmp_path / "a")]) == 0
    (made,) = recorder.made
    assert made.closed and made.out_dir == str(tmp_path / "a")
    assert {int(r["seed"]) for r in made.rows} == {0, 1} and len(made.rows) >= 2
    assert made.config is not None  # the run's resolved config, as the dashboards get
    # Run-only: a resume may add or drop it.
    assert "logger" not in sweep.parse_spec([*ARGV, "--logger", "recorder"]).comparable()


def test_an_unknown_logger_is_one_line_before_anything_is_written(tmp_path, capsys):
    with pytest.raises(SystemExit):
        sweep.main([*ARGV, "--logger", "nope", "--out", str(tmp_path / "b")])
    assert "invalid --logger 'nope'; valid choices are" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
