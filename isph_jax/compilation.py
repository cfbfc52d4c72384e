"""XLA compiler options for the engine's compiled functions, and ``jit`` with them.

On the CPU backend, jaxlib 0.10's XLA hands some fusions to the YNNPACK library
(``__ynn_fusion`` in the compiled HLO).  For the shapes of SPH pair sums that is a large
slowdown: the squared distance ``sum(d * d, axis=-1)`` over jax-md's (N, 9 x cell
capacity, 2) candidate array became a YNN reduce that took 1.7-4 ms at N = 2,500 where
XLA's own loop takes a fraction of that.  Measured on this project's 2-core CPU machine
(jaxlib 0.10.2, float64, tgv nx = 50, Xu shifting): one forced jax-md dense rebuild
7.1 ms with YNN fusions, 4.3 ms without; a whole scanned ``tgv`` step 15.5 ms against
12.1 ms (``benchmarks/speed_accuracy.py`` compares whole runs).  ``options()`` therefore
turns YNN fusions off (``xla_cpu_experimental_ynn_fusion_type = ""``) on the CPU
backend; on other backends, and on jaxlib builds that do not know the option (it is
probed once with a trivial compilation), it is empty.

Every function the engine compiles itself (:func:`isph_jax.simulate`'s chunks, the
differentiable runs' ``fit`` and ``ensemble``) uses these options.  In a script of your
own, compile with :func:`jit` (``jax.jit`` with the options) or pass
``compiler_options=isph_jax.compilation.options()`` to ``jax.jit``; or set
``XLA_FLAGS=--xla_cpu_experimental_ynn_fusion_type=`` before JAX starts, which applies
it to everything.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

__all__ = ["options", "jit"]

_CPU = {"xla_cpu_experimental_ynn_fusion_type": ""}


@functools.lru_cache(maxsize=None)
def _probe(backend: str) -> tuple:
    if backend != "cpu":
        return ()
    try:
        jax.jit(lambda a: a + 1).lower(jnp.zeros(2)).compile(compiler_options=dict(_CPU))
    except Exception:  # an older or newer jaxlib without the option: compile as is
        return ()
    return tuple(_CPU.items())


def options() -> dict:
    """The compiler options for the default backend (a fresh dict; may be empty)."""
    return dict(_probe(jax.default_backend()))


def jit(fn=None, **kwargs):
    """``jax.jit(fn, compiler_options=options(), **kwargs)``; usable as a decorator."""
    if fn is None:
        return functools.partial(jit, **kwargs)
    return jax.jit(fn, compiler_options=options() | kwargs.pop("compiler_options", {}), **kwargs)
