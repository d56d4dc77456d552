"""A run whose policy stops moving says so once, in one line, with what to change."""

from __future__ import annotations

import numpy as np
from test_gym_grid import CONFIG as GRID_CONFIG

from cimppo_jax import PenaltyConfig
from cimppo_jax.gym.runner import run_gym
from cimppo_jax.penalties.cim import cim_variant, frozen_hint
from cimppo_jax.runs import RunOptions, frozen
from cimppo_jax.runs.frozen import FrozenPolicyNotice


def test_the_notice_comes_once_after_the_streak():
    notice = FrozenPolicyNotice("hint.", threshold=1e-5, updates=4)
    still = {"approx_kl": np.full((2, 3), 1e-7)}
    moving = {"approx_kl": np.array([[1e-7, 1e-3, 1e-7], [1e-7, 1e-7, 1e-7]])}
    assert notice.observe(still, 0) is None  # 3 still updates
    assert notice.observe(moving, 3) is None  # one row moved at update 5: the streak is 1
    note = notice.observe(still, 6)  # 4 in a row: updates 6-9
    assert note is not None and "updates 6-9" in note and note.endswith("hint.")
    assert "\n" not in note
    assert notice.observe(still, 9) is None  # once
    assert FrozenPolicyNotice().observe({"loss": np.zeros((1, 50))}, 0) is None


def test_the_hint_names_the_square_root_cims_dead_zone():
    sqrt = frozen_hint(PenaltyConfig(penalty="cim", squared=False))
    assert "dead zone" in sqrt and "--squared" in sqrt
    assert "dead zone" not in frozen_hint(PenaltyConfig(penalty="cim", squared=True))
    assert "coefficient" in frozen_hint(PenaltyConfig(penalty="clip"))
    for kernel in ("biweight", "gaussian"):
        assert "dead zone" in frozen_hint(cim_variant("paper", kernel=kernel))
        assert "dead zone" not in frozen_hint(cim_variant("squared", kernel=kernel))


def test_a_run_that_does_not_learn_prints_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(frozen, "FROZEN_UPDATES", 2)
    hp = GRID_CONFIG.hparams.replace(actor_lr=1e-12)  # the policy cannot move
    config = GRID_CONFIG.replace(hparams=hp)
    opts = RunOptions(chunk_updates=1, eval_every=0, progress=False, write_policies=False)
    run_gym(config, [0], out_dir=tmp_path / "still", options=opts)
    lines = [x for x in capsys.readouterr().out.splitlines() if "has not moved" in x]
    assert len(lines) == 1 and "approx KL <" in lines[0] and "coefficient" in lines[0]
    # A run that learns prints nothing: the design card's slow test (test_design_card.py).
