"""Modules that moved, importable from their old paths (``import cimppo_jax.kernels`` still
works): an import of an old name returns the module at its new path, the same object."""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

#: old module path -> where it lives now.
MOVED = {
    "cimppo_jax.kernels": "cimppo_jax.divergences.kernels",
    "cimppo_jax.cim": "cimppo_jax.divergences.cim",
    "cimppo_jax.kl": "cimppo_jax.divergences.kl",
    "cimppo_jax.objectives": "cimppo_jax.penalties",
    "cimppo_jax.variants": "cimppo_jax.penalties.cim",
    "cimppo_jax.config": "cimppo_jax.penalties.config",
    "cimppo_jax.losses": "cimppo_jax.ppo.losses",
    "cimppo_jax.gae": "cimppo_jax.ppo.gae",
    "cimppo_jax.normalizer": "cimppo_jax.ppo.normalizer",
    "cimppo_jax.networks": "cimppo_jax.ppo.networks",
    "cimppo_jax.numpy_policy": "cimppo_jax.gym.numpy_policy",
    "cimppo_jax.configio": "cimppo_jax.runs.configio",
    "cimppo_jax.ppo.brax_trainer": "cimppo_jax.brax.trainer",
    "cimppo_jax.ppo.runner": "cimppo_jax.brax.runner",
    "cimppo_jax.ppo.parallel": "cimppo_jax.brax.mesh",
    "cimppo_jax.ppo.blocking": "cimppo_jax.brax.blocking",
}


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Consulted after the normal finders, which no longer find an old path."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        return importlib.import_module(MOVED[spec.name])

    def exec_module(self, module):
        pass  # already executed at its new path


def install() -> None:
    if not any(isinstance(f, _MovedModules) for f in sys.meta_path):
        sys.meta_path.append(_MovedModules())


def alias(old: str) -> None:
    """Binds ``old`` to its new module now: for an old module path whose last part is also a
    function of the package (``cimppo_jax.cim``), so that importing the old path later does
    not replace the package's function attribute with the module."""
    sys.modules.setdefault(old, importlib.import_module(MOVED[old]))
