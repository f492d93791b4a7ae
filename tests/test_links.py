"""Fans around points (mesh 1-rings, tangent-plane Delaunay neighbours) and the PL index."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eigengrad import shapes
from eigengrad.laplacian import point_geometry
from eigengrad.links import Fans, link_index, mesh_fans, tangent_fans


def _triangles(fans: Fans):
    return {(int(c), frozenset((int(a), int(b)))) for c, a, b in zip(fans.centre, fans.a, fans.b)}


def _cloud_fans(points):
    geom = point_geometry(points)
    return tangent_fans(geom.points, geom.frames, geom.knn_idx, geom.tree)


def test_icosphere_cloud_fans_are_its_mesh_rings(small_icosphere):
    v, faces = small_icosphere
    cloud = _cloud_fans(v @ Rotation.random(random_state=0).as_matrix().T)
    mesh = mesh_fans(faces, v.shape[0])
    assert cloud.closed.all() and mesh.closed.all()
    assert _triangles(cloud) == _triangles(mesh)


def test_jittered_sheet_fans_are_consistent_and_open_at_the_border():
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(0)
    u, w = np.meshgrid(np.arange(20.0), np.arange(20.0))
    p = np.column_stack([u.ravel(), w.ravel(), np.zeros(u.size)])
    p[:, :2] += rng.uniform(-0.2, 0.2, (u.size, 2))
    fans = _cloud_fans(p)
    # Away from the border every triangle is in the fans of all three of its corners.
    inner = (np.minimum(u, w).ravel() >= 2) & (np.maximum(u, w).ravel() <= 17)
    assert fans.closed[inner].all()
    tri = np.sort(np.column_stack([fans.centre, fans.a, fans.b]), axis=1)
    _, counts = np.unique(tri[inner[tri].all(axis=1)], axis=0, return_counts=True)
    assert np.all(counts == 3)
    # A point on the convex hull has a gap of at least half a turn: its link is open.
    hull = ConvexHull(p[:, :2]).vertices
    assert not fans.closed[hull].any()


def test_square_grid_takes_one_diagonal_per_square():
    """Four cocircular points: both diagonals pass the empty-circle test; one is kept, alike in
    all four corners' fans, so the grid becomes one triangulation."""
    u, w = np.meshgrid(np.arange(9.0), np.arange(9.0))
    p = np.column_stack([u.ravel(), w.ravel(), np.zeros(u.size)])
    fans = _cloud_fans(p)
    inner = (np.minimum(u, w) >= 1) & (np.maximum(u, w) <= 7)
    np.testing.assert_array_equal(fans.closed, inner.ravel())
    tri = np.sort(np.column_stack([fans.centre, fans.a, fans.b]), axis=1)
    _, counts = np.unique(tri[fans.closed[tri].all(axis=1)], axis=0, return_counts=True)
    assert np.all(counts == 3)
    for centre in np.flatnonzero(inner.ravel()):
        ring = set(fans.a[fans.centre == centre]) | set(fans.b[fans.centre == centre])
        offsets = {tuple(np.rint(p[q, :2] - p[centre, :2]).astype(int)) for q in ring}
        axis = {(1, 0), (-1, 0), (0, 1), (0, -1)}
        assert axis <= offsets and len(offsets) == 6  # the 4 axis neighbours and 2 diagonals


def test_clumpy_random_samples_give_one_triangulation():
    """Independent uniform samples (clumps and gaps): many fans need more than 10 candidates,
    and the corners of a few small regions disagree; after widening and mending the indices of
    random functions still sum to 2."""
    for seed in (0, 1):
        p = np.random.default_rng(seed).normal(size=(4000, 3))
        p /= np.linalg.norm(p, axis=1, keepdims=True)
        fans = _cloud_fans(p)
        assert fans.closed.all()
        for s in range(3):
            labels, mult = link_index(np.random.default_rng(s).normal(size=p.shape[0]), fans)
            assert np.where(labels == 2, -mult, np.where(labels > 0, 1, 0)).sum() == 2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_indices_add_up_to_the_euler_characteristic(small_icosphere, seed):
    """Banchoff: on a closed triangulated surface the indices of any function sum to 2."""
    v, _ = small_icosphere
    fans = _cloud_fans(v @ Rotation.random(random_state=seed).as_matrix().T)
    values = np.random.default_rng(seed).normal(size=v.shape[0])  # many critical points
    labels, mult = link_index(values, fans)
    index = np.where(labels == 2, -mult, np.where(labels > 0, 1, 0))
    assert np.count_nonzero(labels) > 50
    assert index.sum() == 2


@pytest.mark.parametrize("sampler, seed", [("polar", 2), ("patches", 7), ("waves", 4), ("uniform", 1)])
def test_sphere_samplings_give_one_triangulation(sampler, seed):
    """Every fan triangle is in its three corners' fans, V - E + F = 2, and the indices of
    random functions sum to 2 (before crossing edges were resolved, near-cocircular quads
    kept both diagonals here and sums of 0 or 1 occurred)."""
    p = shapes.sample_sphere(4000, sampler, seed=seed)
    fans = _cloud_fans(p)
    assert fans.closed.all()
    tri = np.sort(np.column_stack([fans.centre, fans.a, fans.b]), axis=1)
    faces, counts = np.unique(tri, axis=0, return_counts=True)
    assert np.all(counts == 3)
    edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [0, 2]]]), axis=1), axis=0)
    assert p.shape[0] - edges.shape[0] + faces.shape[0] == 2
    for s in range(4):
        labels, mult = link_index(np.random.default_rng(s).normal(size=p.shape[0]), fans)
        assert np.where(labels == 2, -mult, np.where(labels > 0, 1, 0)).sum() == 2
