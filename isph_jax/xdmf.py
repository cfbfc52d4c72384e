"""XDMF 3 for a run's frames (ParaView, VisIt): a temporal collection of Polyvertex
grids whose data items point into the frame files."""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

__all__ = ["xdmf_grid", "xdmf_document"]


def _item(src, shape, dtype):
    kind = "Int" if np.issubdtype(dtype, np.integer) else "Float"
    dims = " ".join(str(s) for s in shape)
    return (f'<DataItem Dimensions="{dims}" NumberType="{kind}" '
            f'Precision="{np.dtype(dtype).itemsize}" Format="HDF">{src}</DataItem>')


_ATTRS = [("velocity", "v", "Vector"), ("pressure", "p", "Scalar"), ("phi", "phi", "Scalar"),
          ("phase", "phase", "Scalar"), ("surface", "surface", "Scalar")]


def xdmf_grid(meta: dict, name: str, t: float, *, frames: str = "frames") -> str:
    """The XDMF grid of one frame file ``name`` (a relative path) at time ``t``;
    ``meta``: field -> (shape, dtype) of one frame (``x``: (N, d)); ``frames``: the
    folder holding ``particles.h5``."""
    n, d = meta["x"][0]
    out = [f'<Grid Name={quoteattr(name)} GridType="Uniform">', f'<Time Value="{t!r}"/>',
           f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1">',
           _item(f"{frames}/particles.h5:/connectivity", (n, 1), np.int64), "</Topology>",
           f'<Geometry GeometryType="{"XY" if d == 2 else "XYZ"}">',
           _item(f"{name}:/x", (n, d), meta["x"][1]), "</Geometry>"]
    for label, key, kind in _ATTRS:
        if key in meta:
            shape, dtype = meta[key]
            out += [f'<Attribute Name="{label}" AttributeType="{kind}" Center="Node">',
                    _item(f"{name}:/{key}", shape, dtype), "</Attribute>"]
    out += ['<Attribute Name="kind" AttributeType="Scalar" Center="Node">',
            _item(f"{frames}/particles.h5:/kind", (n,), np.int8), "</Attribute>", "</Grid>"]
    return "\n".join(out)


def xdmf_document(grids) -> str:
    """The XDMF document of a temporal collection of ``grids`` (:func:`xdmf_grid`'s)."""
    return "\n".join(['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>",
                      '<Grid Name="particles" GridType="Collection" CollectionType="Temporal">',
                      *grids, "</Grid>", "</Domain>", "</Xdmf>", ""])

