"""jax's persistent compilation cache for the scripts that train: a second run of the same
command (the main job, a resumed sweep, the next batch of a comparison) reads its compiled
XLA programs from disk instead of compiling them again. Tracing still runs; only the XLA
compilation is skipped.

The cache directory is ``$CIMPPO_XLA_CACHE`` if set (``off``: no cache), else
``$XDG_CACHE_HOME/cimppo-jax/xla`` (``~/.cache/cimppo-jax/xla``). A cache the user set up
(``JAX_COMPILATION_CACHE_DIR`` or ``jax.config``) is left as it is. jax keys every entry by
the program, the jax and XLA versions, the backend and the compile options, so a stale entry
is never used.
"""

from __future__ import annotations

import os

import jax

ENV = "CIMPPO_XLA_CACHE"
#: Programs that compile faster than this are not written (XLA's own default is 1 s).
MIN_COMPILE_SECONDS = 1.0


def default_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "cimppo-jax", "xla")


def enable_compilation_cache() -> str | None:
    """Turns the cache on for this process (before its first compile); returns its
    directory, or ``None`` when it is off."""
    chosen = os.environ.get(ENV, "").strip()
    if chosen.lower() == "off":
        return None
    existing = jax.config.jax_compilation_cache_dir
    if existing:
        return existing
    path = chosen or default_dir()
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return path
