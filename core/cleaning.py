"""Input as users bring it, made fit for the operators without losing a row.

Scans overlap and exports repeat: the same position may appear on several rows, and meshes
carry triangles with a repeated corner or no area. :func:`prepare_input` computes on the
distinct points and the triangles that have area, and says how to give every input row its
result (a repeated row gets its twin's). Vertices that lie on no triangle are refused with
the flag that fixes them, or, when cleaning is asked for, left out of a cleaned mesh that is
then the output.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from . import validation
from .areas import triangle_areas

__all__ = ["PreparedInput", "prepare_input", "DUPLICATE_TOLERANCE", "FLAT_TOLERANCE"]

#: Points closer than this times the bounding box' largest side are one point.
DUPLICATE_TOLERANCE = 1e-12
#: Triangles with an area below this times the largest side squared carry no area (as the
#: mesh-Laplace operator counts them).
FLAT_TOLERANCE = 1e-14


@dataclass
class PreparedInput:
    """What to compute on and what to write.

    Attributes
    ----------
    points : (d, 3) ndarray
        The distinct points the operators see (the input's units).
    source_rows : (d,) ndarray of int
        The input row each of them comes from (``f[source_rows]`` gives a function read from
        the file on ``points``).
    faces : (m, 3) ndarray of int or None
        Triangles on ``points`` that have area, or None for a point cloud.
    rows : (r,) ndarray of int
        For every output vertex, its row in ``points`` (``values[rows]`` spreads a result
        computed on ``points`` to the output).
    output_points : (r, 3) ndarray
        The vertices to write: the input's, or the cleaned mesh's.
    output_faces : (k, 3) ndarray of int or None
        The triangles to write, or None.
    notes : list of str
        Sentences for the summary saying what was merged, dropped or kept.
    duplicate_rows : int
        Input rows that repeat another row's position.
    degenerate_faces : int
        Triangles dropped for a repeated corner or no area.
    loose_vertices : int
        Vertices on no triangle with area.

    Examples
    --------
    >>> import numpy as np
    >>> prepared = prepare_input(np.vstack([np.zeros(3), np.eye(3)]))
    >>> prepared.points.shape, prepared.faces is None, prepared.duplicate_rows
    ((4, 3), True, 0)
    """

    points: np.ndarray
    source_rows: np.ndarray
    faces: np.ndarray | None
    rows: np.ndarray
    output_points: np.ndarray
    output_faces: np.ndarray | None
    notes: list[str] = field(default_factory=list)
    duplicate_rows: int = 0
    degenerate_faces: int = 0
    loose_vertices: int = 0


def _plural(count: int, word: str, many: str | None = None) -> str:
    return f"{count} {word if count == 1 else (many or word + 's')}"


def _twins(points: np.ndarray) -> np.ndarray:
    """For every point, the first row with the same position (within the tolerance)."""
    scale = float(np.ptp(points, axis=0).max())
    pairs = cKDTree(points).query_pairs(DUPLICATE_TOLERANCE * scale, output_type="ndarray")
    n = points.shape[0]
    if pairs.size == 0:
        return np.arange(n)
    graph = coo_matrix((np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, component = connected_components(graph, directed=False)
    first = np.full(component.max() + 1, n, dtype=np.int64)
    np.minimum.at(first, component, np.arange(n))
    return first[component]


def prepare_input(points, faces=None, mesh_operator: bool | None = None, clean: bool = False,
                  clean_flag: str = "--clean") -> PreparedInput:
    """Merge repeated points, drop triangles without area and check for loose vertices.

    Parameters
    ----------
    points : (n, 3) array_like
        Input positions (any units).
    faces : (m, 3) array_like of int or None, optional
        Input triangles, or None for a point cloud.
    mesh_operator : bool or None, optional
        Whether the mesh-Laplace operator will be used (then every vertex must lie on a
        triangle with area); None means "when there are faces".
    clean : bool, optional
        Leave loose vertices out instead of refusing them; the output is then the cleaned
        mesh (distinct vertices on triangles with area), not the input.
    clean_flag : str, optional
        How the caller spells the cleaning option, for the error message.

    Returns
    -------
    PreparedInput
        Without ``clean`` its output is the input itself (every row, in order) less the
        triangles without area, and ``rows`` maps each input row to its distinct point.

    Raises
    ------
    ValueError
        When a mesh for the mesh operator has vertices on no triangle with area and ``clean``
        is False (the message names the rows and ``clean_flag``), or when the points
        themselves are unusable (see :func:`eigengrad.validation.check_points`).

    Examples
    --------
    >>> import numpy as np
    >>> p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0.0]])
    >>> prepared = prepare_input(p)
    >>> prepared.points.shape[0], prepared.rows.tolist()
    (4, [0, 1, 2, 3, 1])
    >>> print(prepared.notes[0])
    1 row repeats the position of another (computed once; each gets its twin's result)

    A tetrahedron with a fifth vertex on no triangle is refused, or left out with ``clean``:

    >>> tetra = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    >>> extra = np.vstack([p[:4], [[5.0, 5.0, 5.0]]])
    >>> prepare_input(extra, tetra)
    Traceback (most recent call last):
        ...
    ValueError: 1 vertex lie on no triangle with area (rows [4]); ...
    >>> cleaned = prepare_input(extra, tetra, clean=True)
    >>> cleaned.output_points.shape, cleaned.loose_vertices
    ((4, 3), 1)
    """
    p = validation.check_points(points)
    n = p.shape[0]
    twin = _twins(p)
    distinct = np.flatnonzero(twin == np.arange(n))
    compact = np.full(n, -1, dtype=np.int64)
    compact[distinct] = np.arange(distinct.size)
    rows = compact[twin]
    notes = []
    duplicates = n - distinct.size
    if duplicates:
        notes.append(f"{_plural(duplicates, 'row')} {'repeats' if duplicates == 1 else 'repeat'} the position "
                     "of another (computed once; each gets its twin's result)")
    f = None if faces is None or np.asarray(faces).size == 0 else np.asarray(faces)
    if f is None:
        return PreparedInput(p[distinct], distinct, None, rows, p, None, notes, duplicates)
    f = validation.check_faces(f, n, allow_degenerate=True)
    merged = rows[f]
    scale = float(np.ptp(p, axis=0).max())
    repeated = (merged[:, 0] == merged[:, 1]) | (merged[:, 1] == merged[:, 2]) | (merged[:, 0] == merged[:, 2])
    flat = repeated | (triangle_areas(p, f) <= FLAT_TOLERANCE * scale**2)
    if flat.any():
        notes.append(f"dropped {_plural(int(flat.sum()), 'triangle')} with a repeated corner or no area "
                     f"(first: {np.flatnonzero(flat)[:5].tolist()})")
    kept = merged[~flat]
    if kept.shape[0] == 0:
        raise ValueError(f"faces: all {f.shape[0]} triangles have a repeated corner or no area")
    use_mesh = mesh_operator if mesh_operator is not None else True
    on_triangle = np.zeros(distinct.size, dtype=bool)
    on_triangle[kept.ravel()] = True
    loose = np.flatnonzero(~on_triangle)
    if use_mesh and loose.size and not clean:
        input_rows = distinct[loose]
        raise ValueError(f"{_plural(loose.size, 'vertex', 'vertices')} lie on no triangle with area (rows "
                         f"{input_rows[:8].tolist()}{' ...' if loose.size > 8 else ''}); the mesh-Laplace "
                         f"operator needs every vertex on a triangle: rerun with {clean_flag} to compute "
                         "on the rest (the output is then the cleaned mesh), or use the point-cloud "
                         "operator (--laplacian points)")
    if use_mesh and clean:
        used = np.flatnonzero(on_triangle)
        renumber = np.full(distinct.size, -1, dtype=np.int64)
        renumber[used] = np.arange(used.size)
        cleaned_points = p[distinct[used]]
        cleaned_faces = renumber[kept]
        if loose.size:
            notes.append(f"left out {_plural(loose.size, 'vertex', 'vertices')} on no triangle with area")
        if duplicates or flat.any() or loose.size:
            notes.append(f"{clean_flag}: the output is the cleaned mesh ({_plural(used.size, 'vertex', 'vertices')}, "
                         f"{_plural(cleaned_faces.shape[0], 'triangle')}), not the input's {n} vertices")
        return PreparedInput(cleaned_points, distinct[used], cleaned_faces, np.arange(used.size), cleaned_points,
                             cleaned_faces, notes, duplicates, int(flat.sum()), int(loose.size))
    output_faces = f[~flat] if flat.any() else f
    return PreparedInput(p[distinct], distinct, kept, rows, p, output_faces, notes, duplicates, int(flat.sum()),
                         int(loose.size) if use_mesh else 0)
