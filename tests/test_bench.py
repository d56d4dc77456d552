"""The benchmark package at tiny sizes: every section measured once, no timing thresholds.

One module-scoped run of all four sections (Brax's own trainer among them) feeds every
section test, so each program compiles once; the rest are unit tests of the helpers.
"""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import pytest

from experiments.bench import backends, cli, cliff, devices, fused, host, limits, report, scaling
from experiments.bench import table as t
from experiments.bench.brax_reference import device_put_replicated_shim
from experiments.bench.flops import matmul_flops
from experiments.bench.settings import Setting, Sizes
from experiments.bench.stats import compare, finite_positive, median, pair_ratios, penalty_cost

# End to end (subprocesses, whole runs): CI runs them with `pytest -m slow`.
pytestmark = pytest.mark.slow

# Tiny but complete: a real Brax run beside ours on Brax's trivial test env "fast"
# (compiles in seconds), one epoch of 2 minibatches. The scaling section's one num_envs
# (8 envs x 2 steps x 1 call = scaling_steps) is this same Setting, so it reuses the
# fused section's compiled program.
TINY = Setting("fast", 8, 2, 1, num_minibatches=2, num_epochs=1)
HAD_DEVICE_PUT_REPLICATED = hasattr(jax, "device_put_replicated")


def tiny_sizes(**changes):
    sizes = Sizes(
        name="tiny",
        repeats=2,
        fused=(TINY,),
        limits=(TINY,),
        limit_targets=(TINY.label,),
        scaling_env="fast",
        scaling_unroll=2,
        scaling_num_envs=(8,),
        scaling_steps=16,
        scaling_minibatches=2,
        scaling_epochs=1,
        seeds=(1, 2),
        seed_num_envs=8,
        seed_updates=1,
        matmul_sizes=(64,),
        host_envs=("Pendulum-v1",),
        host_repeats=1,
        host_unroll={"Pendulum-v1": 16},
        penalties=("clip",),
        backends=("generalized", "positional"),
        backend_envs=("fast",),
        backend_num_envs=4,
        backend_steps=2,
        backend_repeats=2,
        device_counts=(1, 2),
        device_setting=("fast", 8, 2, 2),
        device_repeats=2,
        cliff_envs=(("fast", "generalized", 8, 2),),
        cliff_blocks=(2, 4),
        cliff_repeats=2,
    )
    return dataclasses.replace(sizes, **changes)


def check_comparison(c, b_name, ratio_key):
    a, b = c["steps_per_s"], c[f"{b_name}_steps_per_s"]
    assert finite_positive(a) and finite_positive(b)
    assert finite_positive(c[ratio_key])
    assert len(c["pair_ratios"]) == c["repeats"]
    assert all(finite_positive(r) for r in c["pair_ratios"])
    assert c[ratio_key] == pytest.approx(median(c["pair_ratios"]))


# ---------------------------------------------------------------------------- unit tests


def test_compare_takes_pair_ratios_not_ratio_of_medians():
    a, b = [10.0, 30.0, 20.0], [5.0, 10.0, 40.0]
    c = compare(a, b, b_name="brax", ratio_key="ratio_vs_brax", target=1.25)
    assert c["pair_ratios"] == [2.0, 3.0, 0.5]
    assert c["ratio_vs_brax"] == 2.0  # median of pairs; ratio of medians would be 2.0 too
    assert c["steps_per_s"] == 20.0 and c["brax_steps_per_s"] == 10.0
    assert c["met"] is True
    cost = penalty_cost([9.0, 9.0], [10.0, 10.0])
    assert cost["cost_over_clip"] == pytest.approx(10 / 9 - 1)
    assert cost["met"] is False
    with pytest.raises(ValueError):
        pair_ratios([1.0], [1.0, 2.0])


def test_matmul_flops_multiplies_scans_and_takes_the_dearer_branch():
    x, w = jnp.ones((8, 4)), jnp.ones((4, 3))

    def f(x, w):
        def body(c, _):
            return c, jnp.dot(x, w)

        _, ys = jax.lax.scan(body, 0.0, None, length=5)
        z = jax.lax.cond(ys.sum() > 0, lambda: jnp.dot(x, w @ w.T), lambda: x)
        return ys, z

    flops, whiles = matmul_flops(f, x, w)
    assert whiles == 0
    assert flops == 5 * 2 * 8 * 4 * 3 + (2 * 4 * 3 * 4 + 2 * 8 * 4 * 4)


def test_table_renders_paths_functions_compound_cells_and_missing_values():
    rows = t.labelled(
        {
            "a": {"x": {"y": 1.234}, "n": 2048.0, "m": {"peak_bytes": 3 * 2**20}, "z": 0.5},
            "b": {"x": {}, "n": None, "m": None, "z": float("nan")},
        }
    )
    columns = [
        t.Column("label", "label"),
        t.Column("ratio", "x.y", t.ratio),
        t.Column("rate", "n", t.rate),
        t.Column("pair", ("z", "x.y"), t.num(".2f"), template="{} ({})"),
        t.Column("memory", ("m.peak_bytes", "m.peak_bytes"), t.nbytes),
        t.Column("fn", lambda r: "fixed" if r["label"] == "b" else r["z"] * 2, t.num(".1f")),
    ]
    lines = t.render([t.Heading("Title"), "Intro.", t.Table(columns, rows)])
    assert lines == [
        "### Title",
        "",
        "Intro.",
        "",
        "| label | ratio | rate | pair | memory | fn |",
        "|---|---|---|---|---|---|",
        "| a | 1.23x | 2.0k | 0.50 (1.23) | 3.0 MiB / 3.0 MiB | 1.0 |",
        "| b | - | - | - (-) | - / - | fixed |",
        "",
    ]
    with pytest.raises(ValueError, match="invalid report block"):
        t.render([42])


def test_generated_section_keeps_hand_written_text(tmp_path):
    doc = tmp_path / "B.md"
    report.write_generated_section(doc, "table one")
    assert "table one" in doc.read_text()
    doc.write_text(
        "# Benchmarks\n\nIntro.\n\n" + doc.read_text().split("\n\n", 1)[1] + "\n## Notes\n"
    )
    report.write_generated_section(doc, "table two")
    text = doc.read_text()
    assert "Intro." in text and "## Notes" in text and "table two" in text
    assert "table one" not in text
    assert text.count(report.DOC_BEGIN) == 1 and text.count(report.DOC_END) == 1


def test_parse_args_validates_sections():
    args = cli.parse_args(["--quick", "--sections", "fused,host", "--out", "x"])
    assert args.sections == ["fused", "host"] and args.quick
    assert cli.SECTIONS == (
        "cliff",
        "fused",
        "limits",
        "scaling",
        "host",
        "backends",
        "devices",
        "update",
    )
    with pytest.raises(SystemExit):
        cli.parse_args(["--sections", "fused,nope"])
    with pytest.raises(SystemExit):
        cli.parse_args(["--repeats", "0"])
    with pytest.raises(SystemExit):  # Playground's sizes are the fused section's only
        cli.parse_args(["--playground", "--sections", "fused,host"])


def test_playground_sizes_compare_the_dm_control_tasks_with_brax_at_2x():
    from experiments.bench.settings import PLAYGROUND_TASKS, playground_sizes

    sizes = playground_sizes()
    assert [s.env for s in sizes.fused] == list(PLAYGROUND_TASKS)
    assert {(s.net, s.backend, s.unroll_length) for s in sizes.fused} == {("brax", "mjx", 30)}
    assert sizes.fused_target == 2.0 and sizes.penalty_envs == ()
    assert sizes.limits == sizes.fused and sizes.limit_targets == ()
    assert [e[:3] for e in sizes.cliff_envs] == [(t, "mjx", 2048) for t in PLAYGROUND_TASKS]


def test_setting_rejects_an_unknown_network():
    with pytest.raises(ValueError, match="invalid net 'big'"):
        Setting("fast", 8, 2, 1, net="big")


def test_device_put_replicated_shim_stacks_per_device_and_is_removed_after():
    before = getattr(jax, "device_put_replicated", None)
    devices = jax.local_devices()[:1]
    with device_put_replicated_shim():
        out = jax.device_put_replicated({"a": jnp.arange(3.0)}, devices)
    assert out["a"].shape == (1, 3)
    assert jnp.array_equal(out["a"][0], jnp.arange(3.0))
    assert getattr(jax, "device_put_replicated", None) is before  # nothing left behind


# ------------------------------------------------------------------ one run of everything


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    """Every section at tiny sizes through :func:`cli.run`, sharing compiled programs."""
    out = tmp_path_factory.mktemp("bench")
    doc = out / "BENCHMARKS.md"
    doc.write_text("# Benchmarks\n\nHand-written intro.\n")
    results = cli.run(tiny_sizes(), list(cli.SECTIONS), out, ["--tiny"], doc=doc)
    return {"results": results, "json": out / "bench.json", "doc": doc}


def test_run_writes_json_and_doc_and_from_json_renders_the_same(bench_run, tmp_path):
    results = bench_run["results"]
    back = json.loads(bench_run["json"].read_text())
    assert back["sections"] == list(cli.SECTIONS)
    assert set(back["section_times"]) == {"matmul_peak", *cli.SECTIONS}
    assert back["fused"][TINY.label]["comparisons"]["ours_vs_brax"]["ratio_vs_brax"] > 0
    names = {row["target"].split(" (")[0] for row in back["targets"]}
    assert names >= {"fused >= 3.5x Brax", "training >= 0.9x rollout-only"}
    for row in back["targets"]:
        assert row["value"] is None or math.isfinite(row["value"])
    text = bench_run["doc"].read_text()
    assert text.startswith("# Benchmarks\n\nHand-written intro.\n")
    for heading in (
        "### Targets",
        "### 0. The batch-size cliff",
        "### 1. Fused",
        "### 2. Limits",
        "### 3. Scaling",
        "### 4. Host adapter",
        "### 5. Brax physics backends",
        "### 6. Forced CPU host devices",
    ):
        assert heading in text
    assert "| setting | ours steps/s | Brax steps/s |" in text
    assert f"| {TINY.label} | " in text
    # the tables are a function of bench.json alone
    again = tmp_path / "again.md"
    cli.main(["--from-json", str(bench_run["json"]), "--doc", str(again)])
    assert again.read_text().split(report.DOC_BEGIN)[1] == text.split(report.DOC_BEGIN)[1]
    assert cli.targets(back) == back["targets"]
    assert results["sizes"] == back["sizes"] == "tiny"


def test_fused_section_compares_ours_with_brax(bench_run):
    r = bench_run["results"]["fused"][TINY.label]
    assert r["setting"]["env_steps_per_training_step"] == TINY.batch
    assert r["setting"]["brax_batch_size"] * TINY.num_minibatches == TINY.num_envs
    ours, brax = r["runs"]["ours_clip"], r["runs"]["brax_clip"]
    for run in (ours, brax):
        assert len(run["steps_per_s_repeats"]) == 2
        assert finite_positive(run["compile_s"])
        assert finite_positive(run["memory"]["peak_bytes"])
    c = r["comparisons"]["ours_vs_brax"]
    check_comparison(c, "brax", "ratio_vs_brax")
    pairs = pair_ratios(ours["steps_per_s_repeats"], brax["steps_per_s_repeats"])
    assert c["pair_ratios"] == pytest.approx(pairs)
    assert isinstance(c["met"], bool)
    # Brax's trainer ran on this jax; its stand-in for device_put_replicated is gone again
    assert hasattr(jax, "device_put_replicated") == HAD_DEVICE_PUT_REPLICATED
    assert [row["target"] for row in fused.targets(bench_run["results"]["fused"])] == [
        f"fused >= 3.5x Brax ({TINY.label})"
    ]


def test_limits_section_splits_the_step(bench_run):
    r = bench_run["results"]["limits"][TINY.label]
    check_comparison(r["train_vs_rollout_limit"], "rollout_only", "ratio_vs_limit")
    split = r["time_split_per_training_step"]
    for key in ("train_s", "rollout_s", "update_s"):
        assert finite_positive(split[key])
    assert 0 < split["update_share"] < 1
    flops = r["update_flops"]
    assert finite_positive(flops["matmul_flops_per_update"])
    assert finite_positive(flops["flops_per_s"]) and finite_positive(flops["efficiency_vs_peak"])
    assert flops["matmul_size"] == 64
    (row,) = limits.targets(bench_run["results"]["limits"])
    assert row["value"] == r["train_vs_rollout_limit"]["ratio_vs_limit"]


def test_scaling_section_compares_vmapped_with_sequential_seeds(bench_run):
    r = bench_run["results"]["scaling"]
    (row,) = r["num_envs"]
    assert row["num_envs"] == 8 and finite_positive(row["steps_per_s"])
    assert row["ratio_vs_smallest"] == 1.0
    one, two = r["seeds"]
    assert "vmapped" not in one and finite_positive(one["sequential"]["seconds"])
    assert two["num_seeds"] == 2 and isinstance(two["met"], bool)
    assert finite_positive(two["ratio_vs_sequential"])
    pairs = pair_ratios(two["sequential"]["seconds_repeats"], two["vmapped"]["seconds_repeats"])
    assert two["pair_ratios"] == pytest.approx(pairs)
    assert two["ratio_vs_sequential"] == pytest.approx(median(pairs))
    md = "\n".join(t.render(scaling.report(r, bench_run["results"])))
    assert "| 1 x 8 | (one program) |" in md and "| 2 x 8 | " in md


def test_cliff_section_times_every_block_and_picks_one(bench_run):
    r = bench_run["results"]["cliff"]["fast/generalized"]
    assert r["rows"] == 8 and set(r["runs"]) == {"2", "4", "8"}  # 8: one unblocked call
    for run in r["runs"].values():
        assert len(run["steps_per_s_repeats"]) == 2 and finite_positive(run["steps_per_s"])
    assert r["runs"]["8"]["ratio_vs_unblocked"] == 1.0
    assert r["chosen"] in (2, 4, 8)
    (row,) = cliff.targets(bench_run["results"]["cliff"])
    assert row["met"] == cliff.agrees(r["table"], r["chosen"], 8)
    md = "\n".join(t.render(cliff.report(bench_run["results"]["cliff"], {})))
    assert "| fast/generalized | 8 x 2 | 2: " in md and "all 8: " in md


def test_pick_block_takes_the_largest_block_before_the_cliff():
    rates = {128: 50.0, 256: 52.0, 512: 55.0, 1024: 51.0, 2048: 11.0, 4096: 10.0}
    assert cliff.pick_block(rates) == 1024  # 51 >= 0.9 x 55
    assert cliff.pick_block({512: 30.0, 1024: 33.0, 2048: 32.0}) == 2048  # no cliff
    assert cliff.agrees(1024, 1024, 4096) and not cliff.agrees(512, 1024, 4096)
    assert cliff.agrees(0, 2048, 2048) and cliff.agrees(4096, 2048, 2048)
    assert not cliff.agrees(1024, 2048, 2048)


def test_host_section_measures_or_says_why_not(bench_run):
    r = bench_run["results"]["host"]
    reason = host.host_unavailable()
    if reason is not None:
        assert r == {"skipped": reason}
        (row,) = host.targets(r)
        assert row["met"] is None and row["note"] == reason
        return
    p = r["Pendulum-v1"]
    assert p["config"]["unroll_length"] == 16 and p["config"]["preset"] == "tuned"
    check_comparison(p["train_vs_raw_env"], "raw_env", "ratio_vs_limit")
    split = p["time_split_per_update"]
    assert finite_positive(split["env_stepping_s"]) and finite_positive(split["update_s"])
    assert split["env_share"] + split["policy_and_host_share"] + split["update_share"] == (
        pytest.approx(1.0)
    )


def test_host_report_says_why_it_was_skipped():
    blocks = host.report({"skipped": "no gymnasium"}, {})
    assert t.render(blocks)[2] == "Skipped: no gymnasium"


def test_backends_section_times_every_backend(bench_run):
    r = bench_run["results"]["backends"]["fast"]
    assert r["num_envs"] == 4 and r["steps_per_call"] == 2
    assert set(r["runs"]) == {"generalized", "positional"}
    for run in r["runs"].values():
        assert len(run["steps_per_s_repeats"]) == 2
        assert finite_positive(run["steps_per_s"]) and finite_positive(run["compile_s"])
    assert r["fastest"] in r["runs"]
    assert r["runs"][r["fastest"]]["ratio_vs_fastest"] == 1.0
    md = "\n".join(t.render(backends.report(bench_run["results"]["backends"], {})))
    assert "| fast | 4 x 2 | " in md


def test_backends_report_names_a_failed_backend():
    data = {
        "ant": {
            "num_envs": 8,
            "steps_per_call": 2,
            "fastest": None,
            "runs": {"mjx": {"error": "ValueError: no"}},
        }
    }
    md = "\n".join(t.render(backends.report(data, {})))
    assert "| ant | 8 x 2 | failed (-, -) | - |" in md
    assert "`ant` on `mjx` failed: ValueError: no" in md


def test_preset_envs_are_brax_envs():
    from cimppo_jax.brax.presets import PRESETS

    envs = backends.preset_envs()
    assert set(PRESETS) <= set(envs) and "hopper" in envs
    assert backends.preset_num_envs("ant") == PRESETS["ant"]["num_envs"]


def test_devices_section_runs_one_process_per_count(bench_run):
    r = bench_run["results"]["devices"]
    assert [row["num_devices"] for row in r["rows"]] == [1, 2]
    for row in r["rows"]:
        assert "error" not in row, row
        assert row["mesh_size"] == row["num_devices"]
        assert finite_positive(row["steps_per_s"]) and finite_positive(row["first_call_s"])
    assert r["rows"][0]["ratio_vs_first"] == 1.0
    md = "\n".join(t.render(devices.report(r, {})))
    assert "not a speed-up" in md


def test_update_section_times_the_update_beside_its_floor_and_env():
    from experiments.bench import update
    from experiments.bench.section import Context

    sizes = tiny_sizes(
        update_envs=("Pendulum-v1",),
        update_rows=(1, 2),
        update_unroll=16,  # 4 envs x 16: one minibatch of 64, the preset's 10 epochs
        update_repeats=2,
        update_env_steps=4,
        update_train_envs=("Pendulum-v1",),
        update_train_repeats=1,
        update_host_envs=("Pendulum-v1",),
    )
    data = update.measure(sizes, Context())
    one, grid = data.values()
    assert (one["shape"]["rows"], grid["shape"]["rows"]) == (1, 2)
    for r in (one, grid):
        assert r["shape"]["sgd_steps"] == 10 and r["shape"]["minibatch_size"] == 64
        assert r["step_s"] == pytest.approx(r["update_s"] / 10)
        assert finite_positive(r["floor_s"]) and finite_positive(r["update_over_floor"])
        assert finite_positive(r["compile_s"])
        if "env_s" in r:  # envpool installed
            assert 0 < r["env_share_bound"] < 1
    # a grid's update does every row's matmuls
    assert grid["matmul_flops_per_update"] == 2 * one["matmul_flops_per_update"]
    text = "\n".join(t.render(update.report(data, {})))
    assert "### 7. The update alone" in text and "envpool Pendulum-v1 4x16 x2 rows" in text
    if "training" not in one:  # no envpool here: no training, no targets
        return
    for r in (one, grid):
        check_comparison(r["training"]["train_vs_raw"], "raw", "ratio_vs_raw")
    # one row against the host adapter, and the bound the update alone sets
    assert "versus_host" not in grid
    check_comparison(one["versus_host"]["train_vs_host"], "host", "ratio_vs_host")
    host_s = 64 / one["versus_host"]["train_vs_host"]["host_steps_per_s"]
    assert one["versus_host"]["bound_vs_host"] == pytest.approx(host_s / one["update_s"])
    assert "envpool training against the Gymnasium host adapter" in text
    names = [row["target"].split(" (")[0] for row in update.targets(data)]
    assert names == [
        "envpool training >= 0.7x raw stepping",
        "envpool training >= 0.7x raw stepping",
        "envpool training >= 5x the host adapter",
        "2-row envpool program compiles in <= 2x one row",
    ]
