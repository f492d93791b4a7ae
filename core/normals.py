"""Consistently oriented normals, for signs that must agree across a surface (Jacobi sets).

A point cloud's PCA normals are defined up to sign. :func:`orient_normals` flips them so that
neighbours agree, by propagation along a minimum spanning tree of the neighbour graph weighted
by ``1 - |n_i . n_j|`` (Hoppe et al. 1992, as Open3D and PCL do): the tree crosses from a
point to its most parallel neighbours first, so sharp bends are crossed last. Each connected
piece is then turned outwards: on a closed surface the normal at the point farthest from the
piece's centroid points away from it. A mesh's normals come from its faces
(:func:`mesh_vertex_normals`), turned outwards by the sign of the enclosed volume.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from . import validation
from .neighbors import knn, normal_frames, refine_normals

__all__ = ["orient_normals", "mesh_vertex_normals", "mesh_frames", "orientation_agreement", "MAX_REFINE_TILT_DEG"]

#: A mesh normal is tilted to the quadratic height fit over its rings only up to this angle;
#: beyond it the rings fold over the tangent plane (a rim, a crease) and the fit's slope means nothing.
MAX_REFINE_TILT_DEG = 1.0


def _unit_normals(normals, n: int, name: str = "normals") -> np.ndarray:
    nrm = np.asarray(normals, dtype=np.float64)
    if nrm.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3) to match the points, got {nrm.shape}")
    if not np.isfinite(nrm).all():
        raise ValueError(f"{name} contain NaN or Inf")
    length = np.linalg.norm(nrm, axis=1)
    if np.any(length == 0):
        idx = np.flatnonzero(length == 0)
        raise ValueError(f"{name} contain {idx.size} zero vectors (first rows: {idx[:5].tolist()})")
    return nrm / length[:, None]


def orient_normals(points, normals, k: int = 10, neighbor_idx=None) -> np.ndarray:
    """Flip unoriented normals so that they agree over the neighbour graph, outwards.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Positions.
    normals : array_like, shape (n, 3)
        Normals of either sign (e.g. column 2 of the tangent frames).
    k : int, optional
        Neighbours of each point in the graph (ignored when ``neighbor_idx`` is given).
    neighbor_idx : ndarray, shape (n, k), optional
        Neighbour indices to reuse.

    Returns
    -------
    ndarray, shape (n, 3)
        Unit normals, ``+/-`` the input's, consistent along the graph; in each connected piece
        the one at the point farthest from the piece's centroid points away from it (outwards on a
        closed surface; a fixed, unit-free choice on an open one).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, normals, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> unoriented = neighbors.tangent_frames(v, neighbors.knn(v, 10)[1])[:, :, 2]
    >>> bool(np.einsum("nd,nd->n", normals.orient_normals(v, unoriented), v).min() > 0.99)  # outwards
    True
    """
    p = validation.check_points(points)
    n = p.shape[0]
    nrm = _unit_normals(normals, n)
    if neighbor_idx is None:
        k = validation.check_k(k, n)
        _, idx = knn(p, k)
    else:
        idx = np.asarray(neighbor_idx, dtype=np.int64)
        if idx.ndim != 2 or idx.shape[0] != n or idx.min() < 0 or idx.max() >= n:
            raise ValueError(f"neighbor_idx must be an (n={n}, k) array of point indices, got shape {idx.shape}")
    rows = np.repeat(np.arange(n), idx.shape[1])
    cols = idx.ravel()
    off = rows != cols
    rows, cols = rows[off], cols[off]
    dots = np.einsum("ij,ij->i", nrm[rows], nrm[cols])
    # 1 - |cos| is 0 for parallel normals; a tiny floor keeps those edges in the sparse graph.
    weight = 1.0 - np.abs(dots) + 1e-9
    graph = sp.coo_matrix((weight, (rows, cols)), shape=(n, n)).tocsr()
    graph = graph.maximum(graph.T)
    tree = csgraph.minimum_spanning_tree(graph)
    tree = tree + tree.T
    # Parity of flips from the root: with edge weights 1 (keep) and 2 (flip) on a tree, the path
    # length to the root minus its hop count is the number of flips along the path.
    tr = tree.tocoo()
    flip = np.einsum("ij,ij->i", nrm[tr.row], nrm[tr.col]) < 0
    hops = sp.csr_matrix((np.ones(tr.row.size), (tr.row, tr.col)), shape=(n, n))
    cost = sp.csr_matrix((1.0 + flip, (tr.row, tr.col)), shape=(n, n))
    n_pieces, piece = csgraph.connected_components(hops, directed=False)
    # One root per connected piece; distances to the nearest root are those to the own root.
    roots = np.unique(piece, return_index=True)[1]
    depth = csgraph.dijkstra(hops, indices=roots, unweighted=True, min_only=True)
    length = csgraph.dijkstra(cost, indices=roots, min_only=True)
    flips = np.rint(length - depth).astype(np.int64)
    out = nrm * np.where(flips % 2 == 0, 1.0, -1.0)[:, None]
    # Outwards: at the point of each piece farthest from the piece's centroid.
    count = np.bincount(piece, minlength=n_pieces).astype(np.float64)
    centre = np.stack([np.bincount(piece, weights=p[:, d], minlength=n_pieces) for d in range(3)], 1) / count[:, None]
    radial = p - centre[piece]
    dist = np.linalg.norm(radial, axis=1)
    order = np.lexsort((dist, piece))  # by piece, then distance: the last of each piece is farthest
    last = np.flatnonzero(np.r_[piece[order][1:] != piece[order][:-1], True])
    far = order[last]  # (n_pieces,), one per piece in piece order
    sign = np.where(np.einsum("ij,ij->i", out[far], radial[far]) >= 0, 1.0, -1.0)
    return out * sign[piece][:, None]


def mesh_vertex_normals(vertices, faces) -> np.ndarray:
    """Area-weighted vertex normals of a triangle mesh, turned outwards.

    The faces' winding fixes the orientation; if the mesh encloses a negative volume (inward
    winding) all normals are flipped, so that closed meshes always get outward normals.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        Positions.
    faces : array_like, shape (m, 3)
        Vertex indices of the triangles.

    Returns
    -------
    ndarray, shape (n, 3)
        Unit normals.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import normals, shapes
    >>> v, f = shapes.icosphere(2)
    >>> inward = f[:, ::-1]  # wound the other way: still outwards
    >>> bool(np.einsum("nd,nd->n", normals.mesh_vertex_normals(v, inward), v).min() > 0.99)
    True
    """
    v = validation.check_points(vertices, "vertices", min_points=3)
    f = validation.check_faces(faces, v.shape[0])
    acc, length, sign = _area_weighted_normals(v, f)
    if np.any(length == 0):
        idx = np.flatnonzero(length == 0)
        raise ValueError(f"vertices: {idx.size} vertices have no oriented face area (first: {idx[:5].tolist()})")
    return acc / length[:, None] * sign


def _area_weighted_normals(v: np.ndarray, f: np.ndarray):
    """Sum of the faces' area vectors at each vertex, its length, and the sign turning it outwards."""
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    face_n = np.cross(p1 - p0, p2 - p0)  # length: twice the area
    acc = np.zeros_like(v)
    for c in range(3):
        np.add.at(acc, f[:, c], face_n)
    centre = v.mean(axis=0)
    volume = np.einsum("ij,ij->i", p0 - centre, np.cross(p1 - centre, p2 - centre)).sum()
    return acc, np.linalg.norm(acc, axis=1), 1.0 if volume >= 0 else -1.0


def _mixed_winding_vertices(faces: np.ndarray, n: int) -> np.ndarray:
    """(n,) bool: vertices on an edge that two of its faces run the same way (inconsistent winding)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    _, inverse, count = np.unique(e[:, 0] * np.int64(n) + e[:, 1], return_inverse=True, return_counts=True)
    bad = count[inverse] > 1
    out = np.zeros(n, dtype=bool)
    out[e[bad].ravel()] = True
    return out


def mesh_frames(vertices, faces, neighbor_idx) -> np.ndarray:
    """Tangent frames of a mesh's vertices, across the normals from its faces.

    The normal is the area-weighted mean of the faces' (:func:`mesh_vertex_normals`): it belongs
    to the surface the mesh stands for, where a plane fitted to 3-D neighbours tilts on a coarse
    mesh and turns across a thin part. A vertex whose faces cancel (no net area) gets the
    normal of the plane fitted to its neighbours. Faces wound either way are summed on one side.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        Positions.
    faces : array_like, shape (m, 3)
        Vertex indices of the triangles.
    neighbor_idx : ndarray, shape (n, k)
        Neighbours along the mesh (:func:`eigengrad.neighbors.mesh_ring_neighbours`).

    Returns
    -------
    ndarray, shape (n, 3, 3)
        Frames: columns 0 and 1 span the tangent plane (column 0 the neighbours' direction of
        largest spread), column 2 the unit normal, outwards where the faces are wound consistently.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad.shapes import icosphere
    >>> from eigengrad.neighbors import mesh_ring_neighbours
    >>> v, f = icosphere(2)
    >>> frames = mesh_frames(v, f, mesh_ring_neighbours(v, f, 10))
    >>> bool(np.all(np.einsum("ij,ij->i", frames[:, :, 2], v) > 0.99))
    True
    """
    v = validation.check_points(vertices, "vertices", min_points=3)
    f = validation.check_faces(faces, v.shape[0])
    idx = np.asarray(neighbor_idx, dtype=np.int64)
    offsets = v[idx] - v[:, None, :]
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    face_n = np.cross(p1 - p0, p2 - p0)
    acc, length, sign = _area_weighted_normals(v, f)
    mixed = _mixed_winding_vertices(f, v.shape[0])
    if mixed.any():
        # Where neighbouring faces are wound both ways (a convex hull's, a flipped patch), each
        # face's area vector is turned to the side of the largest face at the vertex first.
        corner = f.ravel()
        area = np.repeat(np.linalg.norm(face_n, axis=1), 3)
        order = np.lexsort((-area, corner))
        first = order[np.r_[True, corner[order][1:] != corner[order][:-1]]]
        reference = np.zeros_like(v)
        reference[corner[first]] = face_n[first // 3]
        fixed = np.zeros_like(v)
        for c in range(3):
            side = np.sign(np.einsum("fd,fd->f", face_n, reference[f[:, c]]))
            np.add.at(fixed, f[:, c], face_n * side[:, None])
        acc[mixed] = fixed[mixed]
        length = np.linalg.norm(acc, axis=1)
    bad = length <= 1e-12 * max(float(length.max()), 1e-300)
    nrm = acc / np.where(bad, 1.0, length)[:, None] * sign
    if bad.any():
        off = offsets[bad]
        nrm[bad] = np.linalg.eigh(np.einsum("nki,nkj->nij", off, off))[1][:, :, 0]
    frames = normal_frames(nrm, offsets)
    if idx.shape[1] < 6:
        return frames
    # The faces' mean normal is first-order; the slope of a quadratic height fit over the rings
    # tilts it to second order where the rings are a height field over the plane (small tilt).
    refined = refine_normals(offsets, frames)
    cos = np.einsum("ni,ni->n", refined[:, :, 2], nrm)
    keep = cos >= np.cos(np.radians(MAX_REFINE_TILT_DEG))
    return np.where(keep[:, None, None], refined, frames)


def orientation_agreement(normals, reference) -> float:
    """Fraction of rows where two normal fields point the same way (``n . r > 0``).

    Parameters
    ----------
    normals : array_like, shape (n, 3)
        One normal field.
    reference : array_like, shape (n, 3)
        The other.

    Returns
    -------
    float
        In [0, 1].

    Examples
    --------
    >>> from eigengrad import normals, shapes
    >>> v, f = shapes.icosphere(1)
    >>> n = normals.mesh_vertex_normals(v, f)
    >>> normals.orientation_agreement(n, v), normals.orientation_agreement(-n, v)
    (1.0, 0.0)
    """
    a = np.asarray(normals, dtype=np.float64)
    b = np.asarray(reference, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"normals and reference must be (n, 3) of one shape, got {a.shape} and {b.shape}")
    return float(np.mean(np.einsum("ij,ij->i", a, b) > 0))
