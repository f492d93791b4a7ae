"""Jacobi sets from eigen-gradients, oriented normals, and the Edelsbrunner-Harer mesh reference."""

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

import eigengrad as eg
from eigengrad import shapes
from eigengrad.jacobi import chain_edges, order_polylines
from eigengrad.mesh_topology import mesh_edges
from eigengrad.normals import orientation_agreement


@pytest.fixture(scope="module")
def cloud():
    p = shapes.sample_sphere(1500, "patches", seed=4)
    return p, eg.SpectralBasis.from_points(p, n_eigs=40)


def great_circle(m=720):
    t = np.linspace(0, 2 * np.pi, m, endpoint=False)
    return np.stack([np.cos(t), np.sin(t), 0 * t], 1)


def rotated_icosphere(subdivisions, seed=3):
    v, f = shapes.icosphere(subdivisions)
    # A generic rotation: the axis-aligned icosphere has vertices exactly on z = 0 and on
    # meridian planes, degenerate ties for the combinatorial algorithm.
    return v @ Rotation.random(random_state=seed).as_matrix().T, f


# -- normals --------------------------------------------------------------------------------

@pytest.mark.parametrize("sampler", ["uniform", "polar", "patches"])
def test_orient_normals_outward_on_a_closed_surface(sampler):
    p = shapes.sample_sphere(2000, sampler, seed=7)
    geom = eg.laplacian.point_geometry(p)
    flips = np.random.default_rng(0).choice([-1.0, 1.0], size=(p.shape[0], 1))
    oriented = eg.orient_normals(p, geom.frames[:, :, 2] * flips)
    assert orientation_agreement(oriented, p) == 1.0  # outward everywhere
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", oriented, geom.frames[:, :, 2])), 1.0)


def test_orient_normals_on_a_torus_and_scaled():
    rng = np.random.default_rng(1)
    u, w = rng.uniform(0, 2 * np.pi, (2, 4000))
    R, r = 2.0, 0.7
    p = np.stack([(R + r * np.cos(w)) * np.cos(u), (R + r * np.cos(w)) * np.sin(u), r * np.sin(w)], 1)
    outward = np.stack([np.cos(w) * np.cos(u), np.cos(w) * np.sin(u), np.sin(w)], 1)
    flips = rng.choice([-1.0, 1.0], size=(p.shape[0], 1))
    for scale in (1.0, 300.0):
        oriented = eg.orient_normals(scale * p, outward * flips)
        assert orientation_agreement(oriented, outward) == 1.0


def test_orient_normals_on_separate_pieces():
    a = shapes.sample_sphere(800, "uniform", seed=1)
    b = 0.5 * shapes.sample_sphere(800, "polar", seed=2) + np.array([5.0, 0, 0])
    p = np.vstack([a, b])
    outward = np.vstack([a, (b - [5.0, 0, 0]) / 0.5])
    flips = np.random.default_rng(3).choice([-1.0, 1.0], size=(p.shape[0], 1))
    oriented = eg.orient_normals(p, outward * flips)
    assert orientation_agreement(oriented, outward) == 1.0


def test_mesh_vertex_normals_point_outward_for_either_winding(small_icosphere):
    v, f = small_icosphere
    for faces in (f, f[:, ::-1]):
        n = eg.mesh_vertex_normals(v, faces)
        assert np.einsum("ij,ij->i", n, v).min() > 0.99


def test_orient_normals_bad_input(small_icosphere):
    v, _ = small_icosphere
    with pytest.raises(ValueError, match="shape"):
        eg.orient_normals(v, v[:-1])
    bad = v.copy()
    bad[3] = 0
    with pytest.raises(ValueError, match="zero"):
        eg.orient_normals(v, bad)


# -- the point-cloud Jacobi set ---------------------------------------------------------------

def test_jacobi_of_x_and_y_is_the_great_circle(cloud):
    p, basis = cloud
    js = eg.jacobi_set(basis, p[:, 0], p[:, 1])
    spacing = basis.geometry.local_spacing
    # kappa = <grad x x grad y, n> = z on the unit sphere (outward normals).
    np.testing.assert_allclose(js.kappa, p[:, 2], atol=0.05)
    assert np.all(np.abs(js.positions[:, 2]) <= spacing[js.indices])  # within a spacing of z = 0
    d, _ = cKDTree(js.positions).query(great_circle())
    assert d.max() < spacing.mean()  # the whole circle is covered
    np.testing.assert_array_equal(np.flatnonzero(js.mask), js.indices)
    np.testing.assert_allclose(js.positions, p[js.indices])
    # One closed polyline with no long jumps.
    assert len(js.polylines) >= 1
    main = js.polylines[0]
    assert main[0] == main[-1]
    steps = np.linalg.norm(np.diff(p[main], axis=0), axis=1)
    assert steps.max() < 2.5 * spacing.mean()
    assert set(np.concatenate(js.polylines).tolist()) <= set(js.indices.tolist())


def test_sign_change_rule_holds(cloud):
    p, basis = cloud
    js = eg.jacobi_set(basis, p[:, 0], p[:, 1])
    idx = basis.geometry.knn_idx
    s = np.sign(js.kappa)
    changes = np.any(s[:, None] * s[idx] < 0, axis=1)
    assert np.all(changes[js.indices])  # every member has a neighbour of the other sign
    # ... and is the nearer to zero of at least one such pair.
    k = np.abs(js.kappa)
    nearer = np.any((s[:, None] * s[idx] < 0) & (k[:, None] <= k[idx]), axis=1)
    np.testing.assert_array_equal(nearer, js.mask)


def test_flipped_normals_flip_kappa_not_the_set(cloud):
    p, basis = cloud
    js = eg.jacobi_set(basis, p[:, 0], p[:, 1], normals=p)
    inward = eg.jacobi_set(basis, p[:, 0], p[:, 1], normals=-p)
    np.testing.assert_allclose(inward.kappa, -js.kappa, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(inward.indices, js.indices)


def test_fewer_eigenvectors_give_a_simpler_set(cloud):
    p, basis = cloud
    f = p[:, 0] + 0.3 * np.sin(6 * p[:, 1])
    g = p[:, 1] + 0.3 * np.cos(5 * p[:, 2])
    sizes = [len(eg.jacobi_set(basis, f, g, n_function=k1)) for k1 in (40, 4)]
    # With 4 eigenvectors f and g are linear: the set is one great circle, the smallest.
    assert sizes[1] < sizes[0]
    js4 = eg.jacobi_set(basis, f, g, n_function=4)
    assert len([line for line in js4.polylines if line.size > 5]) == 1


def test_mesh_basis_takes_normals_from_faces(small_icosphere):
    v, f = small_icosphere
    basis = eg.SpectralBasis.from_mesh(v, f, n_eigs=20)
    js = eg.jacobi_set(basis, v[:, 0], v[:, 1])
    np.testing.assert_allclose(js.kappa, v[:, 2], atol=0.05)
    assert np.abs(js.positions[:, 2]).max() < basis.geometry.local_spacing.max()


def test_constant_equal_and_bad_functions(cloud):
    p, basis = cloud
    n = p.shape[0]
    assert len(eg.jacobi_set(basis, np.ones(n), p[:, 1])) == 0
    assert len(eg.jacobi_set(basis, p[:, 0], np.zeros(n))) == 0
    assert len(eg.jacobi_set(basis, p[:, 0], p[:, 0])) == 0  # parallel everywhere: no sign
    with pytest.raises(ValueError, match=str(n)):
        eg.jacobi_set(basis, p[:, 0], p[:-1, 1])
    bad = p[:, 1].copy()
    bad[10] = np.inf
    with pytest.raises(ValueError, match="g contains NaN or Inf"):
        eg.jacobi_set(basis, p[:, 0], bad)
    with pytest.raises(ValueError, match="normals"):
        eg.jacobi_set(basis, p[:, 0], p[:, 1], normals=p[:-1])


# -- the mesh reference (Edelsbrunner-Harer) ---------------------------------------------------

def test_mesh_jacobi_of_linear_functions_is_the_silhouette():
    """For f = x, g = y on a convex mesh, an edge is in the Jacobi set exactly when the
    projection to the xy-plane folds there: its two faces face opposite ways in z."""
    v, f = rotated_icosphere(3)
    js = eg.mesh_jacobi_set(v, f, v[:, 0], v[:, 1])
    edges, opposite, _ = mesh_edges(f)
    face_of = {}
    for t, tri in enumerate(f.tolist()):
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            face_of.setdefault((min(a, b), max(a, b)), []).append(t)
    nz = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])[:, 2]
    silhouette = {e for e, (t1, t2) in face_of.items() if nz[t1] * nz[t2] < 0}
    assert {tuple(e) for e in js.edges.tolist()} == silhouette
    # A closed curve: one cycle through every edge of the set.
    assert len(js.polylines) == 1 and js.polylines[0][0] == js.polylines[0][-1]
    assert js.polylines[0].size == js.edges.shape[0] + 1
    d, _ = cKDTree(js.positions).query(great_circle())
    assert d.max() < 0.14


def test_mesh_jacobi_point_cloud_agree(small_icosphere):
    v, f = rotated_icosphere(3)
    ref = eg.mesh_jacobi_set(v, f, v[:, 0], v[:, 1])
    basis = eg.SpectralBasis.from_points(v, n_eigs=30)
    js = eg.jacobi_set(basis, v[:, 0], v[:, 1])
    spacing = basis.geometry.local_spacing.mean()
    # Every computed point lies within a spacing of the reference and vice versa.
    assert cKDTree(ref.positions).query(js.positions)[0].max() < spacing
    assert cKDTree(js.positions).query(ref.positions)[0].max() < spacing


def test_mesh_jacobi_hand_built_edge():
    """Two triangles folded over one edge: with f = x, g = y the shared edge is a fold of
    the projection exactly when both opposite vertices lie on one side of it in the xy-plane."""
    folded = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0.2], [0.5, 1, -0.2]], float)
    flat = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0.2], [0.5, -1, 0.0]], float)
    faces = np.array([[0, 1, 2], [1, 0, 3]])
    fold = eg.mesh_jacobi_set(folded, faces, folded[:, 0], folded[:, 1])
    assert fold.edges.tolist() == [[0, 1]]
    assert fold.indices.tolist() == [0, 1] and fold.polylines[0].tolist() in ([0, 1], [1, 0])
    assert eg.mesh_jacobi_set(flat, faces, flat[:, 0], flat[:, 1]).edges.shape == (0, 2)
    assert len(eg.mesh_jacobi_set(folded, faces, np.ones(4), folded[:, 1])) == 0
    with pytest.raises(ValueError, match="4"):
        eg.mesh_jacobi_set(folded, faces, folded[:, 0], folded[:3, 1])


# -- ordering -----------------------------------------------------------------------------------

def test_chain_edges_cycles_paths_and_branches():
    cycle = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    lines = chain_edges(cycle)
    assert len(lines) == 1 and lines[0][0] == lines[0][-1] and lines[0].size == 5
    path = np.array([[5, 6], [6, 7], [7, 8]])
    lines = chain_edges(path)
    assert len(lines) == 1 and sorted(lines[0].tolist()) == [5, 6, 7, 8]
    star = np.array([[0, 1], [0, 2], [0, 3]])
    lines = chain_edges(star)
    assert len(lines) == 3 and all(line.size == 2 for line in lines)
    assert chain_edges(np.zeros((0, 2), int)) == []


def test_order_polylines_of_a_circle_and_a_segment():
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    circle = np.stack([np.cos(t), np.sin(t), 0 * t], 1)
    segment = np.stack([np.linspace(3, 4, 10), np.zeros(10), np.zeros(10)], 1)
    p = np.vstack([circle, segment])
    order = np.random.default_rng(0).permutation(p.shape[0])
    lines = order_polylines(p, order, 0.25)
    closed = [line for line in lines if line[0] == line[-1]]
    opened = [line for line in lines if line[0] != line[-1]]
    assert len(closed) == 1 and sorted(set(closed[0].tolist())) == list(range(60))
    assert len(opened) == 1 and sorted(opened[0].tolist()) == list(range(60, 70))
