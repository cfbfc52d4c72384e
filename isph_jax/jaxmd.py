"""jax-md's ``space`` and ``partition`` without the rest of its package.

``import jax_md`` runs the package's ``__init__``, which imports every submodule
(``energy``, ``nn`` and through it ``e3nn_jax`` and SciPy, ``rigid_body``, ...), of
which this engine uses nothing (the cost: ``benchmarks/RESULTS.md``, "Why the code is as
it is").  :func:`load` registers
``jax_md`` as a bare package (its ``__path__`` only, ``__init__`` not executed) and
imports the two submodules from it, which import only each other, ``util`` and
``dataclasses``.

The bare package resolves any other attribute by importing that submodule on first use
(``jax_md.energy`` still works in the same process), and if ``jax_md`` is already
imported it is used as it is.  Should a jax-md release need its ``__init__`` for these
two modules, the bare import fails and :func:`load` imports the whole package instead
(slower, same result); ``tests/app/test_startup.py`` checks which path ran.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
import types

__all__ = ["load", "space", "partition"]


class _BarePackage(types.ModuleType):
    """``jax_md`` with its ``__init__`` not run; other submodules are imported on use."""

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        try:
            return importlib.import_module(f"{self.__name__}.{name}")
        except ModuleNotFoundError as err:
            raise AttributeError(f"module 'jax_md' has no attribute {name!r}") from err


def _bare():
    spec = importlib.util.find_spec("jax_md")
    if spec is None or spec.submodule_search_locations is None:
        raise ModuleNotFoundError("jax_md: not installed (pip install jax-md)")
    pkg = _BarePackage("jax_md")
    pkg.__spec__, pkg.__path__, pkg.__file__ = spec, list(spec.submodule_search_locations), spec.origin
    pkg.__package__ = "jax_md"
    sys.modules["jax_md"] = pkg
    try:
        return (importlib.import_module("jax_md.space"), importlib.import_module("jax_md.partition"))
    except Exception:
        for name in [m for m in sys.modules if m == "jax_md" or m.startswith("jax_md.")]:
            del sys.modules[name]
        raise


def load() -> tuple[types.ModuleType, types.ModuleType, str]:
    """``(space, partition, how)``: ``how`` is ``"bare"`` (the two submodules only),
    ``"loaded"`` (``jax_md`` was already imported) or ``"full"`` (the fallback)."""
    if "jax_md" in sys.modules:
        how = "bare" if isinstance(sys.modules["jax_md"], _BarePackage) else "loaded"
        return (importlib.import_module("jax_md.space"),
                importlib.import_module("jax_md.partition"), how)
    try:
        return (*_bare(), "bare")
    except ModuleNotFoundError:
        raise
    except Exception:
        import jax_md  # noqa: F401  the whole package, as a release may require

        return (importlib.import_module("jax_md.space"),
                importlib.import_module("jax_md.partition"), "full")


space, partition, HOW = load()
