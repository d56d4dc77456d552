"""Atomic checkpoints of a complete training state (orbax), with a fallback when damaged.

Orbax writes each step into a temporary directory and renames it when complete, so a run
killed mid-save leaves the previous checkpoint intact (and the temporary directory, which
the next :class:`Checkpointer` on that directory removes). The metadata is strict JSON:
NaN and infinity are stored as ``null``.

Orbax refuses zero-size arrays (MJX physics states hold some, e.g. ``pipeline_state.act`` of a
model without actuator activations). They hold no data, so each is saved as a marker (a small
int64 array: :data:`EMPTY_MARKER`, then the shape) and restored as the template's leaf of
the same place (its shape, dtype and sharding), after checking the marker's shape agrees.

A checkpoint damaged after it was written (a truncated or deleted file) cannot be read:
:meth:`Checkpointer.restore` then warns in one line and restores the newest older step
that can be read, which is why at least two steps are kept.
"""

from __future__ import annotations

import os
import warnings

import jax
import numpy as np
import orbax.checkpoint as ocp

from cimppo_jax.runs.metrics import to_json

#: Prefix of the name a damaged step is moved to (orbax ignores names that are not numbers).
DAMAGED_PREFIX = "damaged-"


class DamagedCheckpointWarning(UserWarning):
    """The latest checkpoint could not be read; an older one was restored instead."""


class CheckpointRestoreError(RuntimeError):
    """No checkpoint of a directory could be restored."""


def _reason(e: BaseException, limit: int = 160) -> str:
    # Tensorstore's messages run to kilobytes: the type and the first line say enough.
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    text = f"{type(e).__name__}: {text}" if text else type(e).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_empty(x) -> bool:
    return getattr(x, "shape", None) is not None and 0 in tuple(x.shape)


#: First entry of the marker a zero-size array is saved as (then its shape): odd and beyond
#: 2**53, so no float array read back as int64 and no real array dimension can equal it.
EMPTY_MARKER = -(2**62) - 1


def _marker(shape) -> np.ndarray:
    return np.asarray([EMPTY_MARKER, *shape], np.int64)


def _mark_empty(tree):
    """``tree`` with each zero-size array replaced by its marker (what orbax can store)."""
    return jax.tree.map(lambda x: _marker(x.shape) if _is_empty(x) else x, tree)


def _refill_empty(restored, like):
    """``like``'s zero-size leaves put back where ``restored`` holds their shape markers.

    A marker that is not the template leaf's shape (a checkpoint of another model) is a
    ``ValueError``, like any shape mismatch orbax finds.
    """

    def refill(path, r, template):
        if not _is_empty(template):
            return r
        r = np.asarray(r)
        if r.shape != (template.ndim + 1,) or not np.array_equal(r, _marker(template.shape)):
            raise ValueError(
                f"{jax.tree_util.keystr(path)}: the checkpoint holds no zero-size array of "
                f"shape {tuple(template.shape)} there (a state of another kind?)"
            )
        if isinstance(template, jax.Array | np.ndarray):
            return template  # zero-size: nothing to restore but its shape and placement
        return np.zeros(template.shape, template.dtype)

    return jax.tree_util.tree_map_with_path(refill, restored, like)


def _sync(name: str) -> None:
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


class Checkpointer:
    """Saves and restores ``(state pytree, JSON metadata)`` pairs under ``directory``.

    ``max_to_keep`` (at least 2): the newest steps kept; an older one is what a damaged
    latest step falls back to.
    """

    def __init__(self, directory, max_to_keep: int = 2):
        if not isinstance(max_to_keep, int) or max_to_keep < 2:
            raise ValueError(
                f"max_to_keep must be an int >= 2 (a damaged latest checkpoint falls back "
                f"to the one before), got {max_to_keep!r}"
            )
        self.directory = os.path.abspath(os.fspath(directory))
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep,
            enable_async_checkpointing=False,
            create=True,
            cleanup_tmp_directories=True,
        )
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    @property
    def collective(self) -> bool:
        """Whether a save is a collective of several processes: each must save each step."""
        return jax.process_count() > 1

    def latest_step(self) -> int | None:
        return self._manager.latest_step()

    def all_steps(self) -> list:
        """The steps on disk, oldest first (damaged ones included until set aside)."""
        return sorted(self._manager.all_steps())

    def save(self, step: int, state, meta: dict) -> None:
        """Writes ``state`` and ``meta`` for ``step`` and waits until it is on disk.

        Saving a step that is already on disk is an error (orbax's).
        """
        self._manager.save(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(_mark_empty(state)),
                meta=ocp.args.JsonSave(to_json(meta)),
            ),
            force=True,
        )
        self._manager.wait_until_finished()

    def _restore_step(self, step: int, abstract, like):
        restored = self._manager.restore(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()
            ),
        )
        return _refill_empty(restored["state"], like), restored["meta"]

    def restore(self, like, set_aside: bool = False):
        """``(step, state, meta)`` of the newest checkpoint that can be read, or ``None``.

        ``like`` is a state of the right structure, shapes and dtypes (e.g. a fresh init).
        When the latest step cannot be read (a file truncated or deleted), the next older
        one is tried, and so on; if one is restored, a :class:`DamagedCheckpointWarning`
        (one line) names the steps skipped and why. With ``set_aside`` (what a resume
        wants: it will save those steps again) the skipped steps are renamed
        ``damaged-<step>-<n>`` in the same directory, kept for inspection and ignored by
        orbax. If no step can be read, :class:`CheckpointRestoreError` names each step
        and its reason, and nothing is moved.
        """
        steps = sorted(self._manager.all_steps(), reverse=True)
        if not steps:
            return None
        abstract = _mark_empty(jax.tree.map(ocp.utils.to_shape_dtype_struct, like))
        failures = []
        for step in steps:
            try:
                state, meta = self._restore_step(step, abstract, like)
            except Exception as e:  # any failure to read the step: try the one before
                failures.append((step, e))
                continue
            if failures:
                self._report(step, failures, set_aside)
            return step, state, meta
        listed = "; ".join(f"step {s}: {_reason(e)}" for s, e in failures)
        raise CheckpointRestoreError(
            f"no checkpoint in {self.directory} can be restored ({listed})"
        ) from failures[-1][1]

    def _report(self, step: int, failures: list, set_aside: bool) -> None:
        moved = {}
        if set_aside:
            _sync("cimppo_jax.checkpoint.restored")  # every process has read its step
            if jax.process_index() == 0:
                moved = {s: self._set_aside(s) for s, _ in failures}
            _sync("cimppo_jax.checkpoint.set_aside")
            self._manager.reload()
        skipped = "; ".join(
            f"{s}: {_reason(e)}" + (f", moved to {moved[s]}" if s in moved else "")
            for s, e in failures
        )
        warnings.warn(
            f"{self.directory}: restored checkpoint {step}; newer ones cannot be read ({skipped})",
            DamagedCheckpointWarning,
            stacklevel=3,
        )

    def _set_aside(self, step: int) -> str:
        n = 0
        while os.path.exists(os.path.join(self.directory, f"{DAMAGED_PREFIX}{step}-{n}")):
            n += 1
        name = f"{DAMAGED_PREFIX}{step}-{n}"
        os.rename(os.path.join(self.directory, str(step)), os.path.join(self.directory, name))
        return name

    def close(self):
        self._manager.close()
