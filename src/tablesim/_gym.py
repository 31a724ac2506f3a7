"""Register tablesim's envs with Gymnasium without making every ``import tablesim`` load Gymnasium.

Gymnasium 1.x has no plugin entry points, and importing it costs each worker process about 0.2 s. So
``import tablesim`` registers the env ids at once when Gymnasium is already loaded, and otherwise the moment
it is first imported (a one-shot import hook), so ``import tablesim, gymnasium; gymnasium.make(
"tablesim/TableTop-v0")`` works in either order, while ``import tablesim.geometry`` never loads Gymnasium.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys


def _register() -> None:
    from tablesim.envs import register_envs

    register_envs()


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds nothing itself: when ``gymnasium`` is imported, it lets the normal finders load it and then
    registers the envs, and removes itself."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            _register()

        spec.loader.exec_module = exec_then_register
        return spec


def register_envs_lazily() -> None:
    """Register the env ids now if Gymnasium is loaded, else when it is first imported."""
    if "gymnasium" in sys.modules:
        _register()
    elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterGymnasium())
