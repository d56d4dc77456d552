"""What the project knows about each task, one row per task: the facts every part reads.

A row holds the task's trainer kind, how each backend makes it (the Gymnasium id and
arguments, envpool's id), the paper's id, kernel and dimensions, the scores a random and a
maximal policy reach (for normalised scores), the range its plots show, its budgets (the
paper's reading, the tuned preset's, the equal-budget comparison's) and the learning target
the presets are held to. The backends read their tasks from here (``gym.envs.TASKS``,
``envpool.envs.TASKS``); the trainer settings live with each trainer
(``cimppo_jax.brax.presets``, ``cimppo_jax.gym.presets``), so a new task is a row here and,
to be trained with its own settings, a preset row there.
"""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class TaskInfo:
    """One task.

    Attributes:
      name: the env id (Gymnasium's current id, or Brax's env name).
      kind: ``"brax"`` (a Brax or MuJoCo Playground env, the fused trainer) or ``"gym"``.
      bounds: ``(random score, max score)`` for normalised scores, or ``None``.
        inverted_pendulum: 1000 steps of reward 1, a random policy falls at once (about 0).
        LunarLanderContinuous counts as solved at 200; its max is taken as 300.
      return_range: ``(low, high)`` of the return axis in plots (``-inf``: not bounded).
      paper_steps: env steps per run in the paper's reading (Gymnasium tasks).
      tuned_steps: env steps per run of the ``tuned`` preset (Gymnasium tasks).
      comparison_steps: env steps per run of the equal-budget comparison.
      target: ``(return, at steps)`` the tuned preset must reach, or ``None``.
      reference: ``(return, steps)`` of a public PPO reference (the SB3 zoo), or ``None``.
      short: the short name scripts use (``pendulum``), or ``None``.
      equivalence_margin: the margin ``m`` of the equivalence test (TOST,
        :func:`cimppo_jax.analysis.stats.equivalence`): two entries are called equivalent
        on this task only when their paired difference is shown inside ``(-m, m)``, in
        final return and in AUC per step alike (both are returns). ``None``: no
        equivalence is tested. The rule, one for every task: 5% of the task's return range
        ``max - random`` (:data:`EQUIVALENCE_SHARE` of ``bounds``); for
        inverted_double_pendulum, which has no ``bounds``, 5% of 9,360, the return of a
        balanced 1000-step episode (every run that solves it ends there), with 0 as the
        random level (a random policy falls within a few steps). Fixed by this rule, not by
        the results: the same 5% on every task, not chosen per task.
      fall_below: on a task whose runs end in two modes (a walker that walks or falls), a
        run whose final return is below this *fell*; the equal-budget comparison reports
        each entry's fall rate against clip's (``experiments.fair.falls``). ``None``: no
        fall rate.
      gym_id, gym_kwargs: the id and the sorted ``(key, value)`` arguments passed to
        ``gymnasium.make`` (a paper task; ``None``: the name is the id, no arguments).
      paper_id: the id the paper uses (Table II), or ``None`` outside the paper.
      paper_kernel: the CIM kernel the paper uses for this task (Section V).
      obs_size, action_dim: Table II's dimensions (checked against the env in the tests).
      envpool_id: envpool's id of the task (the envpool backend trains these), or ``None``.
    """

    name: str
    kind: str
    bounds: tuple[float, float] | None = None
    return_range: tuple[float, float] | None = None
    paper_steps: int | None = None
    tuned_steps: int | None = None
    comparison_steps: int | None = None
    target: tuple[float, int] | None = None
    reference: tuple[float, int] | None = None
    short: str | None = None
    equivalence_margin: float | None = None
    fall_below: float | None = None
    gym_id: str | None = None
    gym_kwargs: tuple = ()
    paper_id: str | None = None
    paper_kernel: str | None = None
    obs_size: int | None = None
    action_dim: int | None = None
    envpool_id: str | None = None


def paper(gym_id, paper_id, kernel, obs_size, action_dim, kwargs=(), envpool_id=None) -> dict:
    """The fields of one of the paper's Gymnasium tasks (envpool's id: ``gym_id`` unless
    given)."""
    return dict(
        gym_id=gym_id,
        gym_kwargs=tuple(kwargs),
        paper_id=paper_id,
        paper_kernel=kernel,
        obs_size=obs_size,
        action_dim=action_dim,
        envpool_id=envpool_id or gym_id,
    )


#: The equivalence margin's share of a task's return range (``TaskInfo.equivalence_margin``).
EQUIVALENCE_SHARE = 0.05

TASKS = {
    t.name: t
    for t in (
        TaskInfo(
            "inverted_pendulum",
            "brax",
            bounds=(0.0, 1000.0),
            return_range=(0.0, 1000.0),
            comparison_steps=1_000_000,
            equivalence_margin=50.0,
        ),
        TaskInfo(
            "inverted_double_pendulum",
            "brax",
            comparison_steps=5_000_000,
            equivalence_margin=468.0,  # 5% of 9,360 (no bounds: see equivalence_margin)
        ),
        TaskInfo("ant", "brax"),
        TaskInfo(
            "CartpoleSwingup",  # MuJoCo Playground's DM Control task (the fused trainer)
            "brax",
            bounds=(0.0, 1000.0),  # a reward in [0, 1] per step of a 1000-step episode
            return_range=(0.0, 1000.0),
            comparison_steps=2_000_000,
            equivalence_margin=50.0,
        ),
        TaskInfo(
            "Pendulum-v1",
            "gym",
            bounds=(-1200.0, 0.0),
            return_range=(-math.inf, 0.0),
            paper_steps=200_000,  # 1000 episodes of 200 steps
            tuned_steps=300_000,
            comparison_steps=300_000,
            target=(-200.0, 300_000),
            reference=(-172.0, 100_000),
            short="pendulum",
            equivalence_margin=60.0,
            **paper("Pendulum-v1", "Pendulum-v0", "triangular", 3, 1),
        ),
        TaskInfo(
            "LunarLanderContinuous-v3",
            "gym",
            bounds=(-200.0, 300.0),
            paper_steps=1_000_000,
            tuned_steps=1_000_000,
            comparison_steps=1_000_000,
            target=(200.0, 1_000_000),
            reference=(271.0, 1_000_000),
            short="lunar",
            equivalence_margin=25.0,
            **paper(
                "LunarLander-v3",
                "LunarLanderContinuous-v2",
                "triangular",
                8,
                2,
                kwargs=(("continuous", True),),
                envpool_id="LunarLanderContinuous-v3",
            ),
        ),
        TaskInfo(
            "BipedalWalker-v3",
            "gym",
            bounds=(-100.0, 300.0),
            paper_steps=2_000_000,
            tuned_steps=5_000_000,
            comparison_steps=5_000_000,
            target=(250.0, 5_000_000),
            reference=(288.0, 5_000_000),
            short="bipedal",
            equivalence_margin=20.0,
            fall_below=0.0,  # between the modes: about 260 (walks), -70 to -110 (falls)
            **paper("BipedalWalker-v3", "BipedalWalker-v3", "biweight", 24, 4),
        ),
        TaskInfo(
            "BipedalWalkerHardcore-v3",
            "gym",
            bounds=(-100.0, 300.0),
            paper_steps=2_000_000,
            tuned_steps=10_000_000,
            reference=(122.0, 100_000_000),
            short="hardcore",
            equivalence_margin=20.0,
            fall_below=0.0,
            # Its own id, not BipedalWalker-v3 + hardcore=True: that keeps the 1600-step
            # time limit instead of Hardcore's registered 2000.
            **paper("BipedalWalkerHardcore-v3", "BipedalWalkerHardcore-v3", "biweight", 24, 4),
        ),
    )
}


def column(field: str) -> dict:
    """``{task: value}`` of one field, for the tasks that have it (not ``None``)."""
    return {n: getattr(t, field) for n, t in TASKS.items() if getattr(t, field) is not None}
