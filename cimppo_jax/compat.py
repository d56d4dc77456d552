"""The versions a run used, the known breaks between them, and one XLA CPU option.

Three things that depend on what is installed rather than on the algorithm:

- :func:`versions`: the installed versions of the packages a result depends on, read from
  the package metadata (nothing is imported); every ``config.json`` and checkpoint holds them.
- :func:`check_brax_backend`: a known incompatibility (MuJoCo 4.1 removed
  ``MjModel.geom_solmix``, which Brax's own pipelines read when loading a model) as one line
  naming the versions and the fix, raised before a run writes anything.
- :func:`avoid_cpu_scheduler_stall` and :func:`training_jit`: XLA's concurrency-optimised
  CPU scheduler turned off, for a whole process by a script's entry point or for one
  program, on the jax releases where it stalls seed-vmapped training programs. Importing
  the package changes no environment variable.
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
    "envpool",
    "playground",
)

#: The XLA CPU option this module sets, and the jax releases it is set on: ``[since, until)``.
#: On jax 0.10.2 a seed-vmapped training step (16 seeds x 64 envs, 64-wide layers) with the
#: scheduler on stalled for minutes between calls or hung for good (every thread idle), and
#: a seed-vmapped init (the Brax runner's, before inits mapped their rows) hung on every one
#: of 3 tries even when compiled with the option off per program: only the process-wide flag
#: (set before jax starts its CPU backend) ran every program. jax 0.9.2 ran them with the
#: scheduler on. The range is closed at 0.11 because XLA aborts a process on a flag it does
#: not know; whether a newer jax still stalls is what ``experiments/scheduler_probe.py``
#: tells
#: (``pytest -m upstream tests/test_compat.py``, run by CI on the newest versions).
SCHEDULER_OPTION = "xla_cpu_enable_concurrency_optimized_scheduler"
SCHEDULER_STALL_RELEASES = ((0, 10), (0, 11))


def versions(names=PACKAGES) -> dict[str, str | None]:
    """``{distribution: version}`` of ``names`` (default :data:`PACKAGES`; ``None``: not
    installed)."""
    out = {}
    for name in names:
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


def _affected(jax_version: str | None = None) -> bool:
    since, until = SCHEDULER_STALL_RELEASES
    return since <= version_tuple(jax_version or jax.__version__) < until


def scheduler_workaround_applies(platform: str | None = None) -> bool:
    """Whether :func:`training_jit` turns the CPU scheduler off: on CPU, on the jax
    releases of :data:`SCHEDULER_STALL_RELEASES`, unless ``XLA_FLAGS`` sets the option (the
    user's choice wins)."""
    platform = platform or jax.default_backend()
    if platform != "cpu" or SCHEDULER_OPTION in os.environ.get("XLA_FLAGS", ""):
        return False
    return _affected()


def training_compiler_options(platform: str | None = None) -> dict | None:
    """The ``compiler_options`` of a training program (``None``: XLA's defaults)."""
    return {SCHEDULER_OPTION: False} if scheduler_workaround_applies(platform) else None


def training_jit(fun, **kwargs):
    """``jax.jit(fun, **kwargs)`` with :func:`training_compiler_options` for this platform.

    Used for the programs that vmap a training step or a PPO update over seeds or grid
    rows (the Brax runner's chunks, init and evaluation, the host adapter's update). On
    jax 0.10.2 the per-program option was not enough for every such program (see
    :data:`SCHEDULER_STALL_RELEASES`): a script that trains should also call
    :func:`avoid_cpu_scheduler_stall` first, as every ``experiments`` script does.
    """
    options = training_compiler_options()
    if options:
        kwargs["compiler_options"] = {**options, **kwargs.get("compiler_options", {})}
    return jax.jit(fun, **kwargs)


def avoid_cpu_scheduler_stall() -> bool:
    """Turns XLA's concurrency-optimised CPU scheduler off for this process, if it can and
    should; returns whether it did.

    For a script's entry point (the ``experiments`` scripts, the test suite and the
    notebooks call it; importing :mod:`cimppo_jax` never does): it appends
    ``--xla_cpu_enable_concurrency_optimized_scheduler=false`` to ``XLA_FLAGS``, which child
    processes inherit, only on the jax releases of :data:`SCHEDULER_STALL_RELEASES`, only if
    ``XLA_FLAGS`` does not set the option already (the user's choice wins), and only before
    jax has started a backend (after that XLA no longer reads the variable). The option
    affects CPU compiles only, so it is harmless where the programs run on a GPU.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if SCHEDULER_OPTION in flags or not _affected() or _backend_started():
        return False
    os.environ["XLA_FLAGS"] = f"{flags} --{SCHEDULER_OPTION}=false".strip()
    return True


def _backend_started() -> bool:
    from jax._src import xla_bridge  # no public way to ask without starting one

    return bool(getattr(xla_bridge, "_backends", None))
