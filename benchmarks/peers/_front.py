"""The ``dam-break`` scene's surge front, for the peers' runners (NumPy only, so each
peer's own environment can import it)."""
import numpy as np


def leading_edge(x, dx):
    """The fluid's leading edge: sorted x cut at the first gap wider than 3 dx, plus half
    a spacing (a splash ahead of the front does not count)."""
    xs = np.sort(np.asarray(x))
    cut = np.flatnonzero(np.diff(xs) > 3.0 * dx)
    return float((xs[cut[0]] if cut.size else xs[-1]) + 0.5 * dx)
