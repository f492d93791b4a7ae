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


# -- invariants as checked properties ---------------------------------------------------------
def _link_shapes(fans: Fans, n: int):
    """For each point, 'cycle', 'path' or what else its link edges form."""
    kinds = []
    order = np.argsort(fans.centre, kind="stable")
    starts = np.searchsorted(fans.centre[order], np.arange(n + 1))
    for c in range(n):
        rows = order[starts[c]:starts[c + 1]]
        a, b = fans.a[rows].tolist(), fans.b[rows].tolist()
        around: dict[int, list[int]] = {}
        for u, v in zip(a, b):
            around.setdefault(u, []).append(v)
            around.setdefault(v, []).append(u)
        degree = [len(w) for w in around.values()]
        if not around or max(degree) > 2 or c in around:
            kinds.append("other")
            continue
        # Connected: a walk from one vertex reaches all.
        seen, todo = set(), [next(iter(around))]
        while todo:
            u = todo.pop()
            if u not in seen:
                seen.add(u)
                todo += around[u]
        ends = degree.count(1)
        if len(seen) != len(around) or ends not in (0, 2):
            kinds.append("other")
        else:
            kinds.append("cycle" if ends == 0 else "path")
    return np.array(kinds)


def _unique_edges(fans: Fans) -> np.ndarray:
    spokes = np.concatenate([np.column_stack([fans.centre, fans.a]), np.column_stack([fans.centre, fans.b]),
                             np.column_stack([fans.a, fans.b])])
    return np.unique(np.sort(spokes, axis=1), axis=0)


def _crossings_in_tangent_planes(points, frames, fans: Fans) -> int:
    """Pairs of edges, among those of each point's star, that cross properly in its tangent plane."""
    from eigengrad.neighbors import project_to_frames

    n = points.shape[0]
    edges = _unique_edges(fans)
    star = [set() for _ in range(n)]
    for c, a, b in zip(fans.centre.tolist(), fans.a.tolist(), fans.b.tolist()):
        star[c].update((a, b))
    inside = np.zeros(n, dtype=bool)
    crossings = 0
    for p in range(n):
        members = list(star[p] | {p})
        inside[:] = False
        inside[members] = True
        e = edges[inside[edges[:, 0]] & inside[edges[:, 1]]]
        if e.size == 0:
            continue
        uv = project_to_frames((points[e] - points[p]).reshape(1, -1, 3), frames[p][None]).reshape(-1, 2, 2)
        s, t = uv[:, 0], uv[:, 1]  # (m, 2) each
        d = t - s

        def orient(o, dirn, x):
            w = x[None, :, :] - o[:, None, :]
            return dirn[:, None, 0] * w[..., 1] - dirn[:, None, 1] * w[..., 0]

        o1, o2 = orient(s, d, s), orient(s, d, t)  # (i, j): edge j's ends against edge i's line
        share = (e[:, None, :, None] == e[None, :, None, :]).any(axis=(2, 3))
        cross = (o1 * o2 < 0) & (o1.T * o2.T < 0) & ~share
        crossings += int(np.triu(cross, 1).sum())
    return crossings


def _check_fan_invariants(points, fans: Fans, frames, closed_surface: bool):
    n = points.shape[0]
    # Edges are symmetric: q in the star of p exactly when p is in the star of q.
    directed = np.unique(np.concatenate([np.column_stack([fans.centre, fans.a]),
                                         np.column_stack([fans.centre, fans.b])]), axis=0)
    keys = directed[:, 0] * n + directed[:, 1]
    assert np.isin(directed[:, 1] * n + directed[:, 0], keys).all()
    # Each point's link is one cycle (closed) or one path (open).
    kinds = _link_shapes(fans, n)
    assert np.all(kinds != "other")
    np.testing.assert_array_equal(kinds == "cycle", fans.closed)
    assert _crossings_in_tangent_planes(points, frames, fans) == 0
    if closed_surface:
        faces = np.unique(np.sort(np.column_stack([fans.centre, fans.a, fans.b]), axis=1), axis=0)
        assert n - _unique_edges(fans).shape[0] + faces.shape[0] == 2


@pytest.mark.parametrize("sampler, spacing, seed", [("uniform", "random", 0), ("polar", "cvt", 2),
                                                    ("patches", "blue", 7), ("waves", "random", 4)])
def test_fan_invariants_on_sphere_samplings(sampler, spacing, seed):
    p = shapes.sample_sphere(3000, sampler, seed=seed, spacing=spacing)
    geom = point_geometry(p)
    fans = tangent_fans(geom.points, geom.frames, geom.knn_idx, geom.tree)
    assert fans.closed.all()
    _check_fan_invariants(geom.points, fans, geom.frames, closed_surface=True)


def _planar(uv: np.ndarray, seed: int) -> np.ndarray:
    """Planar points rotated into 3-D, moved and scaled (the fans must not notice)."""
    p = np.column_stack([uv, np.zeros(len(uv))])
    return 7.5 * p @ Rotation.random(random_state=seed).as_matrix().T + [3.0, -1.0, 2.0]


@pytest.mark.parametrize("sampling, seed", [("uniform", 0), ("uniform", 1), ("jittered grid", 2)])
def test_planar_fans_are_scipys_delaunay_triangulation(sampling, seed):
    """On points in a plane the tangent planes are that plane, and the fans must be the
    Delaunay triangulation there (scipy.spatial.Delaunay, Qhull) away from the border, where
    the convex hull's long edges are not local; the invariants hold everywhere."""
    from scipy.spatial import Delaunay

    rng = np.random.default_rng(seed)
    if sampling == "uniform":
        uv = rng.uniform(0.0, 1.0, (2000, 2))
    else:
        g = np.arange(45) / 44.0
        uv = np.column_stack([a.ravel() for a in np.meshgrid(g, g)]) + rng.uniform(-0.3, 0.3, (45 * 45, 2)) / 44
    p = _planar(uv, seed)
    geom = point_geometry(p)
    fans = tangent_fans(geom.points, geom.frames, geom.knn_idx, geom.tree)
    _check_fan_invariants(geom.points, fans, geom.frames, closed_surface=False)

    simplices = Delaunay(uv).simplices
    expected = {(int(c), frozenset(int(x) for x in s if x != c)) for s in simplices for c in s}
    far = np.all((uv > 0.12) & (uv < 0.88), axis=1)  # away from the hull's long edges
    ours = {t for t in _triangles(fans) if far[t[0]]}
    theirs = {t for t in expected if far[t[0]]}
    assert far.sum() > 0.5 * len(uv)
    assert ours == theirs
    assert fans.closed[far].all()


# -- noisy closed clouds ------------------------------------------------------------------------
def _torus_cloud(n, major, minor, noise, seed):
    """Area-uniform samples of a torus with Gaussian noise of RMS ``noise`` times its diameter."""
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0.0, 2 * np.pi, (2, 4 * n))
    keep = rng.uniform(0.0, major + minor, 4 * n) < major + minor * np.cos(v)  # area element
    u, v = u[keep][:n], v[keep][:n]
    ring = major + minor * np.cos(v)
    p = np.column_stack([ring * np.cos(u), ring * np.sin(u), minor * np.sin(v)])
    return p + noise * 2 * (major + minor) * rng.standard_normal(p.shape) / np.sqrt(3)


@pytest.mark.parametrize("minor, noise, seed", [(0.35, 0.005, 0), (0.2, 0.01, 1)])
def test_noisy_torus_fans_are_one_closed_surface_of_euler_characteristic_zero(minor, noise, seed):
    """3000 noisy samples of a torus (noise 0.5% and 1% of the diameter, a third to a half of
    the spacing): on fan_geometry's positions and planes every edge is in two triangles, every
    link is a cycle, V - E + F = 0, and the indices of random functions sum to 0."""
    from eigengrad.links import fan_geometry, mesh_edges

    p = _torus_cloud(3000, 1.0, minor, noise, seed)
    geom = point_geometry(p)
    fans = tangent_fans(*fan_geometry(geom.points, geom.tree), geom.knn_idx, geom.tree)
    assert fans.closed.all()
    faces = np.unique(np.sort(np.column_stack([fans.centre, fans.a, fans.b]), axis=1), axis=0)
    edges, _, count = mesh_edges(faces)
    assert np.all(count == 2)
    assert p.shape[0] - edges.shape[0] + faces.shape[0] == 0
    for s in range(3):
        labels, mult = link_index(np.random.default_rng(s).normal(size=p.shape[0]), fans)
        assert np.where(labels == 2, -mult, np.where(labels > 0, 1, 0)).sum() == 0


def test_noisy_sheet_stays_open_at_its_border():
    """The mend closes holes, not borders: a noisy jittered sheet keeps its convex hull open
    and its inner points closed."""
    from scipy.spatial import ConvexHull

    from eigengrad.links import fan_geometry

    rng = np.random.default_rng(3)
    u, w = np.meshgrid(np.arange(30.0), np.arange(30.0))
    p = np.column_stack([u.ravel(), w.ravel(), 0.3 * rng.standard_normal(u.size)])
    p[:, :2] += rng.uniform(-0.3, 0.3, (u.size, 2))
    geom = point_geometry(p)
    fans = tangent_fans(*fan_geometry(geom.points, geom.tree), geom.knn_idx, geom.tree)
    inner = (np.minimum(u, w).ravel() >= 4) & (np.maximum(u, w).ravel() <= 25)
    assert fans.closed[inner].all()
    assert not fans.closed[ConvexHull(p[:, :2]).vertices].any()


def test_noisy_torus_fans_do_not_depend_on_units_or_pose():
    """The same cloud in millimetres, rotated and moved, gets the same closed surface."""
    from eigengrad.links import fan_geometry

    p = _torus_cloud(3000, 1.0, 0.35, 0.005, 4)
    moved = 1000.0 * p @ Rotation.random(random_state=4).as_matrix().T + [250.0, -40.0, 7.0]
    fans = []
    for q in (p, moved):
        geom = point_geometry(q)
        fans.append(tangent_fans(*fan_geometry(geom.points, geom.tree), geom.knn_idx, geom.tree))
    assert fans[0].closed.all()
    assert _triangles(fans[0]) == _triangles(fans[1])
