"""``jnp`` and ``np``-like module proxies imported on first attribute access.

The scene modules (and the case and option modules they use) are imported by the
command line's listing and help; with ``from ..lazy import jnp`` they read like any JAX
code but do not import JAX until a field is first evaluated."""
from __future__ import annotations

import importlib

__all__ = ["LazyModule", "jnp"]


class LazyModule:
    """A module, imported when one of its attributes is first read."""

    def __init__(self, name: str):
        self._name = name
        self._mod = None

    def __getattr__(self, attr):
        if self._mod is None:
            self._mod = importlib.import_module(self._name)
        return getattr(self._mod, attr)

    def __repr__(self):
        return f"<lazy module {self._name!r}>"


jnp = LazyModule("jax.numpy")
