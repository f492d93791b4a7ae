"""Per-vertex PLY properties that PyMeshLab writes but does not read back.

PyMeshLab saves custom per-vertex attributes into a PLY (a scalar as one property, a point as
a list of three numbers) but its PLY reader keeps only the standard properties. This reader
takes the vertex element of such a file so that :func:`eigengrad.meshlab_filter.load_mesh`
can attach the other properties again as custom attributes.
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

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _parse_header(stream, path):
    if stream.readline().strip() != b"ply":
        raise ValueError(f"{path!r} is not a PLY file (it does not start with 'ply')")
    fmt = None
    elements = []  # [name, count, [(name, type) | (name, (count_type, item_type))]]
    while True:
        line = stream.readline()
        if not line:
            raise ValueError(f"{path!r}: PLY header has no end_header line")
        words = line.decode("ascii", errors="replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            elements.append([words[1], int(words[2]), []])
        elif words[0] == "property" and elements:
            if words[1] == "list" and len(words) == 5:
                elements[-1][2].append((words[4], (_type(words[2], path), _type(words[3], path))))
            elif len(words) == 3:
                elements[-1][2].append((words[2], _type(words[1], path)))
            else:
                raise ValueError(f"{path!r}: malformed PLY property line {line!r}")
        else:
            raise ValueError(f"{path!r}: unexpected PLY header line {line!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ValueError(f"{path!r}: unknown PLY format {fmt!r}")
    return fmt, elements


def _type(name: str, path) -> str:
    if name not in _TYPES:
        raise ValueError(f"{path!r}: unknown PLY property type {name!r}")
    return _TYPES[name]


def _binary_rows(stream, properties, count, order, path):
    """Rows of a binary element whose list properties all have the length of the first row's."""
    start = stream.tell()
    fields, offset = [], 0
    for name, kind in properties:
        if isinstance(kind, tuple):
            count_type, item_type = (order + t for t in kind)
            stream.seek(start + offset)
            raw = stream.read(np.dtype(count_type).itemsize)
            length = int(np.frombuffer(raw, count_type)[0]) if raw else 0
            fields.append((f"{name}__count", count_type))
            fields.append((name, item_type, (length,)))
            offset += np.dtype(count_type).itemsize + length * np.dtype(item_type).itemsize
        else:
            fields.append((name, order + kind))
            offset += np.dtype(kind).itemsize
    dtype = np.dtype(fields)
    stream.seek(start)
    data = stream.read(dtype.itemsize * count)
    if len(data) < dtype.itemsize * count:
        raise ValueError(f"{path!r}: PLY vertex data is truncated")
    rows = np.frombuffer(data, dtype=dtype, count=count)
    for name, kind in properties:
        if isinstance(kind, tuple) and not np.all(rows[f"{name}__count"] == rows.dtype[name].shape[0]):
            raise ValueError(f"{path!r}: vertex list property {name!r} has rows of different lengths")
    return rows


def _ascii_rows(stream, properties, count, path):
    lines = [stream.readline().split() for _ in range(count)]
    if len(lines) < count or (lines and not lines[-1]):
        raise ValueError(f"{path!r}: PLY vertex data is truncated")
    table = np.array(lines, dtype=np.float64) if lines else np.zeros((0, 0))
    out, column = {}, 0
    for name, kind in properties:
        if isinstance(kind, tuple):
            length = int(table[0, column]) if count else 0
            if count and not np.all(table[:, column] == length):
                raise ValueError(f"{path!r}: vertex list property {name!r} has rows of different lengths")
            out[name] = table[:, column + 1:column + 1 + length]
            column += 1 + length
        else:
            out[name] = table[:, column]
            column += 1
    return out


def _skip_element(stream, fmt, name, count, properties, path) -> None:
    """Step over an element before the vertices (e.g. a range map's camera)."""
    if fmt == "ascii":
        for _ in range(count):
            stream.readline()
        return
    if any(isinstance(kind, tuple) for _, kind in properties):
        raise ValueError(f"{path!r}: cannot step over the list properties of element {name!r} before the vertices")
    stream.seek(count * sum(np.dtype(kind).itemsize for _, kind in properties), os.SEEK_CUR)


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
    path = os.fspath(path)
    with open(path, "rb") as stream:
        fmt, elements = _parse_header(stream, path)
        names = [element[0] for element in elements]
        if "vertex" not in names:
            raise ValueError(f"{path!r}: the PLY file has no vertex element")
        for name, count, properties in elements[:names.index("vertex")]:
            _skip_element(stream, fmt, name, count, properties, path)
        _, count, properties = elements[names.index("vertex")]
        if fmt == "ascii":
            columns = _ascii_rows(stream, properties, count, path)
            return {name: np.asarray(values, dtype=np.float64) for name, values in columns.items()}
        rows = _binary_rows(stream, properties, count, "<" if fmt == "binary_little_endian" else ">", path)
        return {name: np.array(rows[name], dtype=np.float64) for name, _ in properties}
