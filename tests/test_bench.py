"""Smoke test of the benchmark's measurement functions at tiny sizes (no timing thresholds)."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import pytest

from experiments import bench
from experiments import bench_utils as bu

# Tiny but complete: a real Brax run beside ours on Brax's trivial test env "fast"
# (compiles in seconds), one epoch of 2 minibatches.
TINY = bench.Setting("fast", 8, 2, 1, num_minibatches=2, num_epochs=1)


def tiny_sizes(**changes):
    sizes = bench.Sizes(
        name="tiny", repeats=2, fused=(TINY,), limits=(TINY,), limit_targets=(TINY.label,),
        scaling_env="fast", scaling_unroll=2, scaling_num_envs=(8,),
        scaling_steps=16, scaling_minibatches=2, scaling_epochs=1, seeds=(1, 2),
        seed_num_envs=8, seed_updates=1, matmul_sizes=(64,), host_envs=("Pendulum-v1",),
        host_repeats=1, host_unroll={"Pendulum-v1": 16}, penalties=("clip",),
    )  # fmt: skip
    return dataclasses.replace(sizes, **changes)


def positive_finite(x):
    return bu.finite_positive(x)


def check_comparison(c, b_name, ratio_key):
    a, b = c["steps_per_s"], c[f"{b_name}_steps_per_s"]
    assert positive_finite(a) and positive_finite(b)
    assert positive_finite(c[ratio_key])
    assert len(c["pair_ratios"]) == c["repeats"]
    assert all(positive_finite(r) for r in c["pair_ratios"])
    assert c[ratio_key] == pytest.approx(bu.median(c["pair_ratios"]))


def test_compare_takes_pair_ratios_not_ratio_of_medians():
    a, b = [10.0, 30.0, 20.0], [5.0, 10.0, 40.0]
    c = bu.compare(a, b, b_name="brax", ratio_key="ratio_vs_brax", target=1.25)
    assert c["pair_ratios"] == [2.0, 3.0, 0.5]
    assert c["ratio_vs_brax"] == 2.0  # median of pairs; ratio of medians would be 2.0 too
    assert c["steps_per_s"] == 20.0 and c["brax_steps_per_s"] == 10.0
    assert c["met"] is True
    cost = bu.penalty_cost([9.0, 9.0], [10.0, 10.0])
    assert cost["cost_over_clip"] == pytest.approx(10 / 9 - 1)
    assert cost["met"] is False
    with pytest.raises(ValueError):
        bu.pair_ratios([1.0], [1.0, 2.0])


def test_matmul_flops_multiplies_scans_and_takes_the_dearer_branch():
    x, w = jnp.ones((8, 4)), jnp.ones((4, 3))

    def f(x, w):
        def body(c, _):
            return c, jnp.dot(x, w)

        _, ys = jax.lax.scan(body, 0.0, None, length=5)
        z = jax.lax.cond(ys.sum() > 0, lambda: jnp.dot(x, w @ w.T), lambda: x)
        return ys, z

    flops, whiles = bu.matmul_flops(f, x, w)
    assert whiles == 0
    assert flops == 5 * 2 * 8 * 4 * 3 + (2 * 4 * 3 * 4 + 2 * 8 * 4 * 4)


def test_generated_section_keeps_hand_written_text(tmp_path):
    doc = tmp_path / "B.md"
    bu.write_generated_section(doc, "table one")
    assert "table one" in doc.read_text()
    doc.write_text(
        "# Benchmarks\n\nIntro.\n\n" + doc.read_text().split("\n\n", 1)[1] + "\n## Notes\n"
    )
    bu.write_generated_section(doc, "table two")
    text = doc.read_text()
    assert "Intro." in text and "## Notes" in text and "table two" in text
    assert "table one" not in text
    assert text.count(bu.DOC_BEGIN) == 1 and text.count(bu.DOC_END) == 1


def test_parse_args_validates_sections():
    args = bench.parse_args(["--quick", "--sections", "fused,host", "--out", "x"])
    assert args.sections == ["fused", "host"] and args.quick
    with pytest.raises(SystemExit):
        bench.parse_args(["--sections", "fused,nope"])


def test_host_section_measures_or_says_why_not():
    reason = bench.host_unavailable()
    if reason is not None:
        assert isinstance(reason, str) and reason
        assert bench.section_host(tiny_sizes()) == {"skipped": reason}
        return
    r = bench.section_host(tiny_sizes())["Pendulum-v1"]
    assert r["config"]["unroll_length"] == 16 and r["config"]["preset"] == "tuned"
    check_comparison(r["train_vs_raw_env"], "raw_env", "ratio_vs_limit")
    split = r["time_split_per_update"]
    assert positive_finite(split["env_stepping_s"]) and positive_finite(split["update_s"])
    assert split["env_share"] + split["policy_and_host_share"] + split["update_share"] == (
        pytest.approx(1.0)
    )


@pytest.fixture(scope="module")
def measured():
    """The fused and limits sections at tiny sizes, sharing one compiled trainer."""
    sizes = tiny_sizes()
    cache = {}
    peak = bu.measure_matmul_peak(sizes.matmul_sizes, repeats=2)
    return {
        "machine": bu.machine_info(["--tiny"]),
        "sizes": "tiny",
        "repeats": sizes.repeats,
        "matmul_peak": peak,
        "fused": bench.section_fused(sizes, cache),
        "limits": bench.section_limits(sizes, cache, peak),
        "scaling": bench.section_scaling(sizes, cache),
        "host": {"skipped": "not measured in the test"},
    }


def test_fused_section_compares_ours_with_brax(measured):
    r = measured["fused"][TINY.label]
    assert r["setting"]["env_steps_per_training_step"] == TINY.batch
    assert r["setting"]["brax_batch_size"] * TINY.num_minibatches == TINY.num_envs
    ours, brax = r["runs"]["ours_clip"], r["runs"]["brax_clip"]
    for run in (ours, brax):
        assert len(run["steps_per_s_repeats"]) == 2
        assert positive_finite(run["compile_s"])
        assert positive_finite(run["memory"]["peak_bytes"])
    c = r["comparisons"]["ours_vs_brax"]
    check_comparison(c, "brax", "ratio_vs_brax")
    pairs = bu.pair_ratios(ours["steps_per_s_repeats"], brax["steps_per_s_repeats"])
    assert c["pair_ratios"] == pytest.approx(pairs)
    assert isinstance(c["met"], bool)


def test_limits_section_splits_the_step(measured):
    r = measured["limits"][TINY.label]
    check_comparison(r["train_vs_rollout_limit"], "rollout_only", "ratio_vs_limit")
    split = r["time_split_per_training_step"]
    for key in ("train_s", "rollout_s", "update_s"):
        assert positive_finite(split[key])
    assert 0 < split["update_share"] < 1
    flops = r["update_flops"]
    assert positive_finite(flops["matmul_flops_per_update"])
    assert positive_finite(flops["flops_per_s"]) and positive_finite(flops["efficiency_vs_peak"])


def test_results_serialise_and_render(measured, tmp_path):
    results = dict(measured, targets=bench.targets(measured), wall_s=1.0)
    text = json.dumps(bu.to_jsonable(results))
    back = json.loads(text)
    assert back["fused"][TINY.label]["comparisons"]["ours_vs_brax"]["ratio_vs_brax"] > 0
    assert {t["target"].split(" (")[0] for t in back["targets"]} >= {
        "fused >= 1.25x Brax",
        "training >= 0.5x rollout-only",
    }
    for t in back["targets"]:
        assert t["value"] is None or math.isfinite(t["value"])
    md = bench.render_markdown(results)
    assert "| setting | ours steps/s | Brax steps/s |" in md
    assert "Skipped: not measured in the test" in md


def test_scaling_section_compares_vmapped_with_sequential_seeds(measured):
    r = measured["scaling"]
    (row,) = r["num_envs"]
    assert row["num_envs"] == 8 and positive_finite(row["steps_per_s"])
    one, two = r["seeds"]
    assert "vmapped" not in one and positive_finite(one["sequential"]["seconds"])
    assert two["num_seeds"] == 2 and isinstance(two["met"], bool)
    assert positive_finite(two["ratio_vs_sequential"])
    pairs = bu.pair_ratios(two["sequential"]["seconds_repeats"], two["vmapped"]["seconds_repeats"])
    assert two["pair_ratios"] == pytest.approx(pairs)
    assert two["ratio_vs_sequential"] == pytest.approx(bu.median(pairs))
