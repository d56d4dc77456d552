"""Atomic checkpoints of a complete training state (orbax).

Orbax writes each step into a temporary directory and renames it when complete, so a run
killed mid-save leaves the previous checkpoint intact (and the temporary directory, which
the next :class:`Checkpointer` on that directory removes). The metadata is strict JSON:
NaN and infinity are stored as ``null``.
"""

from __future__ import annotations

import os

import jax
import orbax.checkpoint as ocp

from cimppo_jax.runs.metrics import to_json


class Checkpointer:
    """Saves and restores ``(state pytree, JSON metadata)`` pairs under ``directory``."""

    def __init__(self, directory, max_to_keep: int = 2):
        self.directory = os.path.abspath(os.fspath(directory))
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep,
            enable_async_checkpointing=False,
            create=True,
            cleanup_tmp_directories=True,
        )
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    def latest_step(self) -> int | None:
        return self._manager.latest_step()

    def save(self, step: int, state, meta: dict) -> None:
        """Writes ``state`` and ``meta`` for ``step`` and waits until it is on disk.

        Saving a step that is already on disk is an error (orbax's).
        """
        self._manager.save(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(to_json(meta))
            ),
            force=True,
        )
        self._manager.wait_until_finished()

    def restore(self, like):
        """``(step, state, meta)`` of the latest checkpoint, or ``None`` if there is none.

        ``like`` is a state of the right structure, shapes and dtypes (e.g. a fresh init).
        """
        step = self.latest_step()
        if step is None:
            return None
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        restored = self._manager.restore(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()
            ),
        )
        return step, restored["state"], restored["meta"]

    def close(self):
        self._manager.close()
