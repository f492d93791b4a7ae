"""Per-vertex PLY properties that PyMeshLab writes but does not read back.

PyMeshLab saves custom per-vertex attributes into a PLY (a scalar as one property, a point as
a list of three numbers) but its PLY reader keeps only the standard properties. This module
reads the vertex element of such a file with ``plyfile`` so that
:func:`eigengrad.meshlab_filter.load_mesh` can attach the other properties again as custom
attributes.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["read_vertex_properties", "STANDARD_VERTEX_PROPERTIES"]

#: Vertex properties PyMeshLab's own reader maps onto its mesh (positions, normals, colour,
#: quality, flags, radius, texture coordinates).
STANDARD_VERTEX_PROPERTIES = frozenset({
    "x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "alpha", "r", "g", "b", "a",
    "diffuse_red", "diffuse_green", "diffuse_blue", "diffuse_alpha", "quality", "scalar",
    "confidence", "flags", "radius", "texture_u", "texture_v", "u", "v", "s", "t",
    "texture_s", "texture_t",
})


def _plyfile():
    try:
        import plyfile
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError("reading custom PLY vertex properties needs plyfile: "
                          "pip install 'eigengrad[meshlab]' (or pip install plyfile)") from err
    return plyfile


def read_vertex_properties(path) -> dict[str, np.ndarray]:
    """Every per-vertex property of a PLY file.

    Parameters
    ----------
    path : a PLY file (ASCII or binary).

    Returns
    -------
    dict mapping a property name to an (n,) float64 array, or (n, L) for a list property
    (L = 3 for a point attribute written by PyMeshLab).
    """
    plyfile = _plyfile()
    path = os.fspath(path)
    with open(path, "rb") as stream:
        if stream.read(3) != b"ply":
            raise ValueError(f"{path!r} is not a PLY file (it does not start with 'ply')")
    try:
        data = plyfile.PlyData.read(path)
    except (plyfile.PlyParseError, plyfile.PlyHeaderParseError, ValueError) as err:
        raise ValueError(f"{path!r}: cannot read the PLY file: {err}") from err
    if "vertex" not in [element.name for element in data.elements]:
        raise ValueError(f"{path!r}: the PLY file has no vertex element")
    vertex = data["vertex"]
    out = {}
    for prop in vertex.properties:
        values = vertex[prop.name]
        if isinstance(prop, plyfile.PlyListProperty):
            lengths = np.fromiter((len(row) for row in values), dtype=np.int64, count=len(values))
            if lengths.size and np.any(lengths != lengths[0]):
                raise ValueError(f"{path!r}: vertex list property {prop.name!r} has rows of different "
                                 f"lengths {np.unique(lengths).tolist()}")
            out[prop.name] = (np.vstack(values).astype(np.float64) if lengths.size
                              else np.zeros((0, 0)))
        else:
            out[prop.name] = np.asarray(values, dtype=np.float64)
    return out
