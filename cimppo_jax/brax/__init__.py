"""The fused Brax trainer: rollout, GAE and the shared update in one compiled program.

``trainer`` (TrainConfig, the rollout scan, ``train``), ``runner`` (``run_brax``: a grid
of points x seeds as one program), ``blocking`` (env stepping below the CPU batch-size
cliff), ``mesh`` (devices and placement), ``presets`` (per-task settings).
"""

from cimppo_jax._lazy import lazy_exports

_EXPORTS = {
    "TrainConfig": "cimppo_jax.brax.trainer",
    "make_env": "cimppo_jax.brax.trainer",
    "train": "cimppo_jax.brax.trainer",
    "BraxBackend": "cimppo_jax.brax.runner",
    "run_brax": "cimppo_jax.brax.runner",
    "PRESETS": "cimppo_jax.brax.presets",
    "brax_config": "cimppo_jax.brax.presets",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
