"""The intervals of :mod:`cimppo_jax.analysis.stats` keep their 95% at 5 seeds; verdicts.

The coverage simulation is the reason the comparisons use t intervals: 400 simulated
experiments of 5 normal seeds each (fixed seed, so the numbers are exact), the share of
intervals that contain the true mean or difference.
"""

import numpy as np
import pytest
from scipy import stats as st

from cimppo_jax.analysis import stats

N, SEEDS = 400, 5


def _coverage(intervals, truth):
    return float(np.mean([lo <= truth <= hi for lo, hi in intervals]))


@pytest.fixture(scope="module")
def sims():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, size=(N, SEEDS))  # mean 3
    y = rng.normal(1.0, 5.0, size=(N, SEEDS))  # mean 1, unequal spread: x - y = 2
    shared = rng.normal(0.0, 3.0, size=(N, SEEDS))  # a seed's luck, common to both
    pa = shared + rng.normal(2.0, 1.0, size=(N, SEEDS))
    pb = shared + rng.normal(0.0, 1.0, size=(N, SEEDS))
    return x, y, pa, pb


def test_t_intervals_cover_95_percent_at_5_seeds(sims):
    x, y, pa, pb = sims
    mean = _coverage([stats.t_interval(v) for v in x], 3.0)
    welch = _coverage([stats.welch_interval(a, b) for a, b in zip(x, y, strict=True)], 2.0)
    paired = _coverage([stats.paired_interval(a, b) for a, b in zip(pa, pb, strict=True)], 2.0)
    assert (mean, welch, paired) == (0.94, 0.945, 0.935)
    for c in (mean, welch, paired):
        assert 0.92 <= c <= 0.98


def test_the_bootstraps_undercover_in_the_same_simulation(sims):
    x, y, _, _ = sims
    boot = _coverage(
        [stats.bootstrap_ci(v, num_resamples=2000, seed=i) for i, v in enumerate(x)], 3.0
    )
    diff = _coverage(
        [
            stats.bootstrap_diff_ci(a, b, num_resamples=2000, seed=i)
            for i, (a, b) in enumerate(zip(x, y, strict=True))
        ],
        2.0,
    )
    bca = st.bootstrap(
        (x,), np.mean, axis=-1, method="BCa", n_resamples=2000, rng=0, vectorized=True
    ).confidence_interval
    bca = float(np.mean((bca.low <= 3.0) & (3.0 <= bca.high)))
    # Here 0.84, 0.8625 and 0.8275 (the resampling streams may differ between versions).
    for c in (boot, diff, bca):
        assert c < 0.90
    # And the percentile bootstrap is narrower than the t interval (about 0.6 of it).
    ratio = np.mean(
        [
            np.diff(stats.bootstrap_ci(v, num_resamples=2000, seed=i))[0]
            / np.diff(stats.t_interval(v))[0]
            for i, v in enumerate(x)
        ]
    )
    assert 0.55 < ratio < 0.7


def test_welch_and_paired_match_scipy():
    a, b = [1.0, 4.0, 2.0, 8.0, 5.0], [0.5, 1.0, 1.5, 0.0, 2.0]
    welch = st.ttest_ind(a, b, equal_var=False).confidence_interval()
    assert stats.welch_interval(a, b) == pytest.approx([welch.low, welch.high])
    paired = st.ttest_rel(a, b).confidence_interval()
    assert stats.paired_interval(a, b) == pytest.approx([paired.low, paired.high])
    assert stats.t_interval([1.0, 2.0, 3.0, float("nan")]) == pytest.approx(
        [2 - 4.302652729911275 / np.sqrt(3), 2 + 4.302652729911275 / np.sqrt(3)]
    )
    assert np.isnan(stats.welch_interval([1.0], [1.0, 2.0])[0])
    with pytest.raises(ValueError, match="equal lengths"):
        stats.paired_interval([1.0, 2.0], [1.0])


def test_same_seeds_are_paired_other_seeds_are_welch():
    # A seed's luck moves both penalties: paired, the difference (1 on every seed) is sure.
    a = {0: 10.0, 1: 20.0, 2: 30.0, 3: 41.0}
    b = {0: 9.0, 1: 19.0, 2: 29.0, 3: 40.0}
    d = stats.difference(a, b)
    assert d["method"] == "paired t" and d["seeds"] == 4
    assert d["estimate"] == 1.0 and d["ci95"] == [1.0, 1.0] and d["decided"]
    assert d["direction"] == "a > b"
    # Seeds 0..3 against 4..7: independent samples, and the spread hides the difference.
    d = stats.difference(a, {s + 4: v for s, v in b.items()})
    assert d["method"] == "Welch t" and d["seeds"] == [4, 4]
    assert d["estimate"] == 1.0 and not d["decided"] and d["reason"] == "interval contains 0"
    # A seed with no evaluation (NaN) in one breaks the pairing.
    d = stats.difference({**a, 4: 50.0}, {**b, 4: float("nan")})
    assert d["method"] == "Welch t"


def test_a_tie_at_the_maximum_decides_nothing():
    # inverted_pendulum: 1000 on every seed of all three penalties.
    ip = {p: {s: 1000.0 for s in range(3)} for p in ("clip", "kl", "cim")}
    c = stats.compare_penalties(ip, bounds=(0.0, 1000.0))
    assert c["verdict"] == "not decided" and c["ordering_significant"] is False
    assert all(t["reason"] == "tie at the task's maximum" for t in c["tests"].values())
    sentence = stats.describe_comparison("inverted_pendulum", c)
    assert "does not hold" not in sentence and "NOT" not in sentence
    assert sentence.endswith("the paper's CIM >= Clip > KL is not decided.")
    # Within the tolerance (0.5% of the range: 5) still a tie; below it, decided.
    near = {**ip, "kl": {0: 996.0, 1: 997.0, 2: 996.0}}
    c = stats.compare_penalties(near, bounds=(0.0, 1000.0))
    assert c["tests"]["clip-kl"]["reason"] == "tie at the task's maximum"
    low = {**ip, "kl": {0: 990.0, 1: 991.0, 2: 990.0}}
    c = stats.compare_penalties(low, bounds=(0.0, 1000.0))
    assert c["tests"]["clip-kl"]["direction"] == "clip > kl" and c["verdict"] == "holds"


def test_an_interval_containing_zero_is_not_decided():
    c = stats.compare_penalties(
        {"cim": [1.0, 5.0, 3.0], "clip": [2.0, 4.0, 6.0], "kl": [0.0, 7.0, 2.0]}
    )
    assert c["verdict"] == "not decided" and not any(t["decided"] for t in c["tests"].values())
    sentence = stats.describe_comparison("T", c)
    assert "no pair decided" in sentence and "does not hold" not in sentence


def test_clip_over_kl_decided_and_cim_clip_open_holds_with_the_caveat():
    c = stats.compare_penalties(
        {"cim": [9.0, 13.0, 11.0], "clip": [10.0, 11.0, 12.0], "kl": [0.0, 1.0, 2.0]}
    )
    assert c["verdict"] == "holds" and not c["tests"]["cim-clip"]["decided"]
    assert c["penalties"]["clip"]["ci95"] == pytest.approx(stats.t_interval([10, 11, 12]))
    assert stats.describe_comparison("T", c).endswith(
        "the paper's CIM >= Clip > KL holds (CIM >= Clip not contradicted)."
    )


def test_holm_adjusts_by_hand():
    # Sorted: 0.005 * 4 = 0.02, 0.01 * 3 = 0.03, 0.03 * 2 = 0.06, 0.04 * 1 = 0.04 -> 0.06
    # (the adjusted values never decrease along the order).
    assert stats.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert stats.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert stats.holm([0.02]) == [0.02]
    multitest = pytest.importorskip("statsmodels.stats.multitest")
    p = [0.001, 0.2, 0.013, 0.04, 0.0049, 0.3]
    ref = multitest.multipletests(p, method="holm")[1]
    assert stats.holm(p) == pytest.approx(list(ref))


A = [1.0, 3.0, -2.0, 4.0, 0.5]
B = [0.0, 1.0, -1.0, 2.0, 1.5]  # a - b = 1, 2, -1, 2, -1: mean 0.6


def test_paired_p_and_tost_agree_with_scipy():
    d = stats.difference(dict(enumerate(A)), dict(enumerate(B)), margin=3.0)
    assert d["p"] == pytest.approx(st.ttest_rel(A, B).pvalue)
    a = np.asarray(A)
    lower = st.ttest_rel(a + 3.0, B, alternative="greater").pvalue  # diff > -3
    upper = st.ttest_rel(a - 3.0, B, alternative="less").pvalue  # diff < 3
    eq = d["equivalence"]
    assert eq["p"] == pytest.approx(max(lower, upper)) and eq["margin"] == 3.0
    assert eq["ci90"] == pytest.approx(list(stats.paired_interval(A, B, 0.90)))
    # TOST rejects at 5% exactly when the 90% interval lies inside the margin.
    for m in (0.5, 1.5, 2.0, 2.5, 3.0):
        e = stats.equivalence(A, B, m)
        assert (e["p"] < 0.05) == (-m < e["ci90"][0] and e["ci90"][1] < m)
    welch = stats.equivalence(A, B, 3.0, paired=False)
    ref = st.ttest_ind(a - 3.0, B, equal_var=False, alternative="less").pvalue
    assert welch["p"] == pytest.approx(
        max(ref, st.ttest_ind(a + 3.0, B, equal_var=False, alternative="greater").pvalue)
    )


def test_a_family_says_decided_equivalent_or_not_decided():
    seeds = range(5)
    clip = dict(zip(seeds, [100.0, 110.0, 95.0, 105.0, 90.0], strict=True))
    same = {s: v + dv for (s, v), dv in zip(clip.items(), [1, -1, 2, 0, -2], strict=True)}
    worse = {s: v - 200 + dv for (s, v), dv in zip(clip.items(), [5, -5, 3, 0, -3], strict=True)}
    wide = {s: v + dv for (s, v), dv in zip(clip.items(), [80, -90, 60, -50, 10], strict=True)}
    tests = [stats.difference(x, clip, margin=20.0) for x in (same, worse, wide)]
    assert stats.holm_decisions(tests) == 6  # a difference and an equivalence test each
    raw = [t["p"] for t in tests] + [t["equivalence"]["p"] for t in tests]
    adjusted = [t["p_holm"] for t in tests] + [t["equivalence"]["p_holm"] for t in tests]
    assert adjusted == pytest.approx(stats.holm(raw))
    assert [t["outcome"] for t in tests] == ["equivalent", "decided", "not decided"]
    assert tests[1]["direction"] == "b > a" and tests[1]["decided_holm"]
    # A tie at the maximum is no test: not decided, and not counted in the family.
    top = dict.fromkeys(seeds, 1000.0)
    tie = stats.difference(top, top, task_max=1000.0, tie_tol=5.0, margin=50.0)
    assert tie["p"] is None and tie["equivalence"]["p"] is None
    assert stats.holm_decisions([tie]) == 0 and tie["outcome"] == "not decided"


def test_a_decision_raw_but_not_after_holm_is_not_decided():
    # Raw p 0.03 decides alone; among 4 tests Holm makes it 0.12.
    t = {"p": 0.03, "decided": True}
    others = [{"p": 0.5}, {"p": 0.6}, {"p": 0.7}]
    stats.holm_decisions([t, *others])
    assert t["p_holm"] == pytest.approx(0.12) and t["outcome"] == "not decided"


def _pair(diffs, base=10.0):
    # clip and kl on the same 5 seeds, clip - kl = diffs seed by seed.
    kl = {s: base + s for s in range(len(diffs))}
    return {"clip": {s: v + d for (s, v), d in zip(kl.items(), diffs, strict=True)}, "kl": kl}


def test_a_sweep_family_takes_back_a_raw_decision_holm_does_not_keep():
    # Raw p 0.038 and 0.040: each decided alone; together Holm makes both 0.077.
    a = stats.compare_penalties(_pair([1.0, 2.0, 0.2, 1.5, 0.4]))
    b = stats.compare_penalties(_pair([1.0, 2.0, 0.5, 1.5, 0.1]))
    assert a["tests"]["clip-kl"]["decided"] and a["family"] == 1
    assert stats.holm_comparisons([a, b]) == 2
    for c in (a, b):
        t = c["tests"]["clip-kl"]
        assert t["decided_raw"] and not t["decided"] and t["direction"] is None
        assert t["reason"].startswith("not after Holm (p 0.0") and t["outcome"] == "not decided"
        assert "no pair decided" in stats.describe_comparison("T", c)
    # Adjusting again over a smaller family starts from the raw decisions.
    stats.holm_comparisons([a])
    assert a["tests"]["clip-kl"]["decided"] and a["tests"]["clip-kl"]["reason"] == (
        "interval excludes 0"
    )
    # The verdict follows the adjusted decisions.
    three = {**_pair([1.0, 2.0, 0.2, 1.5, 0.4]), "cim": {s: 100.0 + s for s in range(5)}}
    c = stats.compare_penalties(three)
    assert c["family"] == 3 and c["verdict"] == "holds"
    stats.holm_comparisons([c, b])
    assert not c["tests"]["clip-kl"]["decided"] and c["verdict"] == "not decided"


def test_a_margin_makes_close_penalties_equivalent_not_equal_by_default():
    close = _pair([0.1, -0.2, 0.15, -0.1, 0.05])
    c = stats.compare_penalties(close)
    assert c["tests"]["clip-kl"]["outcome"] == "not decided"
    c = stats.compare_penalties(close, margin=5.0)
    t = c["tests"]["clip-kl"]
    assert t["outcome"] == "equivalent" and not t["decided"] and c["family"] == 2
    sentence = stats.describe_comparison("T", c)
    assert "equivalent (TOST, Holm over 2 tests): clip = kl (within ±5)" in sentence
    # A margin smaller than the spread allows is not shown.
    c = stats.compare_penalties(close, margin=0.01)
    assert c["tests"]["clip-kl"]["outcome"] == "not decided"
