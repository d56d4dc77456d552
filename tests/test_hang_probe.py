"""The hang probe's bookkeeping: the child's XLA flags per arm and the summary's test."""

import pytest

from experiments import hang_probe


def test_each_arm_sets_the_programs_condition_and_only_its_own_flag():
    brax = hang_probe.arm_env("brax", "default")["XLA_FLAGS"]
    assert brax == "--xla_cpu_enable_concurrency_optimized_scheduler=true"
    init = hang_probe.arm_env("envpool-init", "eigen-off")["XLA_FLAGS"].split()
    assert init == [
        "--xla_cpu_enable_concurrency_optimized_scheduler=false",
        "--xla_cpu_multi_thread_eigen=false",
    ]
    # the per-program arm leaves XLA_FLAGS to the program's condition
    jit = hang_probe.arm_env("repro", "eigen-off-jit")["XLA_FLAGS"]
    assert jit == hang_probe.PROGRAM_FLAGS["repro"]
    assert set(hang_probe.MAPPED_ARMS) == {"lax-map", "final"}


def test_the_soaks_arm_leaves_the_flags_to_the_library(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_concurrency_optimized_scheduler=true")
    assert "XLA_FLAGS" not in hang_probe.arm_env("brax", "final")


def test_summary_counts_each_outcome_and_tests_hangs_against_passes():
    tries = [("default", "hang")] * 6 + [("default", "pass")] * 0
    tries += [("eigen-off", "pass")] * 5 + [("eigen-off", "fail")]
    records = [{"arm": a, "outcome": o} for a, o in tries]
    out = hang_probe.summarise(records, ["default", "eigen-off"])
    assert out["counts"] == {
        "default": {"pass": 0, "hang": 6, "fail": 0},
        "eigen-off": {"pass": 5, "hang": 0, "fail": 1},
    }
    assert out["fisher_table_hang_pass"] == [[6, 0], [0, 5]]  # failures are neither
    assert out["fisher_p_two_sided"] == pytest.approx(1 / 462)  # 1 / C(11, 5)
    assert "fisher_p_two_sided" not in hang_probe.summarise(records, ["default"])
