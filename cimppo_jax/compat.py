"""The versions a run used, the known breaks between them, and one XLA CPU option.

Three things that depend on what is installed rather than on the algorithm:

- :func:`versions`: the installed versions of the packages a result depends on, read from
  the package metadata (nothing is imported); every ``config.json`` and checkpoint holds them.
- :func:`check_brax_backend`: a known incompatibility (MuJoCo 4.1 removed
  ``MjModel.geom_solmix``, which Brax's own pipelines read when loading a model) as one line
  naming the versions and the fix, raised before a run writes anything.
- :func:`training_jit`: ``jax.jit`` with XLA's concurrency-optimised CPU scheduler turned
  off for the one program it is given, on CPU and on the jax releases where that scheduler
  was seen to stall seed-vmapped training programs. Nothing here changes ``os.environ``.
"""

from __future__ import annotations

import functools
import importlib.metadata
import inspect
import os
import re

import jax

#: The distributions whose versions a run records (PyPI names).
PACKAGES = (
    "cimppo-jax",
    "jax",
    "jaxlib",
    "flax",
    "optax",
    "brax",
    "mujoco",
    "mujoco-mjx",
    "gymnasium",
    "orbax-checkpoint",
)

#: The XLA CPU option :func:`training_jit` sets, and the first jax release it is set on. On
#: jax 0.10.2 a seed-vmapped training step (16 seeds x 64 envs, 64-wide layers) compiled
#: with the scheduler on stalled for minutes between calls or hung for good; compiled with
#: it off it ran every call. jax 0.9.2 ran the same programs with it on. No release is yet
#: known to have fixed it: ``tests/test_compat.py`` reproduces the condition, so the bound
#: can be closed when one does.
SCHEDULER_OPTION = "xla_cpu_enable_concurrency_optimized_scheduler"
SCHEDULER_STALL_SINCE = (0, 10)


def versions() -> dict[str, str | None]:
    """``{distribution: version}`` of :data:`PACKAGES` (``None``: not installed)."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def version_tuple(text: str | None) -> tuple[int, ...]:
    """``"0.10.2rc1"`` -> ``(0, 10, 2)``: the leading numeric components of a version."""
    parts = []
    for piece in (text or "").split("."):
        m = re.match(r"\d+", piece)
        if not m:
            break
        parts.append(int(m.group()))
        if m.end() < len(piece):
            break
    return tuple(parts)


class IncompatibleVersionsError(RuntimeError):
    """Two installed packages are known not to work together for what was asked."""


@functools.cache
def _brax_reads_geom_solmix() -> bool:
    from brax.io import mjcf

    try:
        return "geom_solmix" in inspect.getsource(mjcf.validate_model)
    except (AttributeError, OSError, TypeError):  # no such function, or no source to read
        return False


def check_brax_backend(backend: str) -> None:
    """Raises :class:`IncompatibleVersionsError` (one line: the versions and the fix) when
    this install's Brax cannot load a model on ``backend``.

    The one known case: MuJoCo 4.1 removed ``MjModel.geom_solmix``, and Brax's model
    validation (used by the ``generalized``, ``positional`` and ``spring`` pipelines, not
    by ``mjx``) reads it. The check looks at the installed code, not at version numbers, so
    it stops firing when either side changes.
    """
    if backend == "mjx":
        return
    import mujoco

    if hasattr(mujoco.MjModel, "geom_solmix") or not _brax_reads_geom_solmix():
        return
    v = versions()
    raise IncompatibleVersionsError(
        f"brax {v['brax']} cannot load its envs on the {backend!r} backend with mujoco "
        f"{v['mujoco']} (MuJoCo 4.1 removed MjModel.geom_solmix, which brax reads); use "
        "--brax-backend mjx, or install the tested versions: "
        "pip install -e . -c constraints.txt (or pip install 'mujoco<4.1' 'mujoco-mjx<4.1')"
    )


def scheduler_workaround_applies(platform: str | None = None) -> bool:
    """Whether :func:`training_jit` turns the CPU scheduler off: on CPU, on jax releases
    from :data:`SCHEDULER_STALL_SINCE`, unless ``XLA_FLAGS`` sets the option (the user's
    choice wins)."""
    platform = platform or jax.default_backend()
    if platform != "cpu" or SCHEDULER_OPTION in os.environ.get("XLA_FLAGS", ""):
        return False
    return version_tuple(jax.__version__) >= SCHEDULER_STALL_SINCE


def training_compiler_options(platform: str | None = None) -> dict | None:
    """The ``compiler_options`` of a training program (``None``: XLA's defaults)."""
    return {SCHEDULER_OPTION: False} if scheduler_workaround_applies(platform) else None


def training_jit(fun, **kwargs):
    """``jax.jit(fun, **kwargs)`` with :func:`training_compiler_options` for this platform.

    Used for the programs that vmap a training step or a PPO update over seeds or grid
    rows (the Brax runner's chunks, the host adapter's update); the option is scoped to
    them, so the rest of a user's process keeps XLA's defaults.
    """
    options = training_compiler_options()
    if options:
        kwargs["compiler_options"] = {**options, **kwargs.get("compiler_options", {})}
    return jax.jit(fun, **kwargs)
