"""Mesh bases on coarse and thin meshes: neighbourhoods along the rings, frames across the faces'
normals, gradients tangent and at least as close to the truth as the piecewise-linear gradient."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

import eigengrad as eg
from eigengrad import shapes
from eigengrad.gradient import pose_neighbourhoods
from eigengrad.neighbors import mesh_gradient_weights, mesh_ring_neighbours, mesh_stencil_weights
from eigengrad.normals import mesh_frames

EZ = np.array([0.0, 0.0, 1.0])


def tangent_part(vec, normals):
    return vec - np.einsum("ij,ij->i", vec, normals)[:, None] * normals


def rel_error(g, truth):
    return np.linalg.norm(g - truth) / np.linalg.norm(truth)


def assert_tangent(basis, g):
    geom, _ = pose_neighbourhoods(basis, 10)
    normal_part = np.abs(np.einsum("ij,ij->i", g, geom.frames[:, :, 2]))
    assert np.all(normal_part <= 1e-6 * np.linalg.norm(g, axis=1) + 1e-300)


@pytest.fixture(scope="module")
def thin_torus():
    P, F, N = shapes.torus()
    return P, F, N, eg.SpectralBasis.from_mesh(P, F, n_eigs=60)


def test_thin_torus_gradient_of_z_is_tangent_and_right(thin_torus):
    """640 vertices, tube 8 edges round. Measured: 1.4% (mesh_gradient 20.7%), max |g| 1.00."""
    P, F, N, basis = thin_torus
    truth = tangent_part(np.tile(EZ, (len(P), 1)), N)
    g = eg.eigen_gradient(basis, P[:, 2])
    assert_tangent(basis, g)
    assert rel_error(g, truth) <= 0.03
    assert np.linalg.norm(g, axis=1).max() <= 1.05
    assert rel_error(g, truth) <= rel_error(eg.mesh_gradient(P, F, P[:, 2]), truth)


def test_ring_neighbours_stay_on_their_sheet():
    """Two parallel grids closer than their spacing: 3-D neighbours mix them, rings never do."""
    n = 12
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    sheet = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    quads = np.array([[i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1]
                      for i in range(n - 1) for j in range(n - 1)])
    tri = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    v = np.concatenate([sheet, sheet + [0.3, 0.2, 0.4]])
    f = np.concatenate([tri, tri[:, ::-1] + n * n])
    idx = mesh_ring_neighbours(v, f, 10)
    side = np.arange(len(v)) >= n * n
    assert idx.shape[1] >= 10
    assert np.all(side[idx] == side[:, None])


def test_piecewise_linear_stencil_is_the_projected_mesh_gradient():
    v, f = shapes.icosphere(2)
    idx = mesh_ring_neighbours(v, f, 10)
    frames = mesh_frames(v, f, idx)
    values = np.sin(2 * v[:, 0]) + v[:, 1] * v[:, 2]
    g2 = np.einsum("nik,nk->ni", mesh_gradient_weights(v, f, frames, idx), np.c_[values, values[idx]])
    g = np.einsum("ndj,nj->nd", frames[:, :, :2], g2)
    pl = tangent_part(eg.mesh_gradient(v, f, values), frames[:, :, 2])
    np.testing.assert_allclose(g, pl, atol=1e-12 * np.abs(pl).max())


def test_stencils_are_exact_for_linear_functions_on_a_flat_mesh():
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(0, 1, 400), rng.uniform(0, 1, 400)]
    from scipy.spatial import Delaunay

    f = Delaunay(pts).simplices
    v = np.c_[pts, np.zeros(len(pts))]
    idx = mesh_ring_neighbours(v, f, 10)
    frames = mesh_frames(v, f, idx)
    values = 3.0 * v[:, 0] - v[:, 1]
    g2 = np.einsum("nik,nk->ni", mesh_stencil_weights(v, f, frames, idx), np.c_[values, values[idx]])
    g = np.einsum("ndj,nj->nd", frames[:, :, :2], g2)
    np.testing.assert_allclose(g, np.tile([3.0, -1.0, 0.0], (len(v), 1)), atol=1e-9)


def test_frames_of_a_mesh_wound_either_way():
    """A convex hull's faces come in either winding; the normals still follow the surface
    (measured on 2000 non-uniform points: mean 0.005 deg from the exact normal, max 1.3 deg)."""
    p = shapes.sample_sphere(2000, "polar", 0)
    f = ConvexHull(p).simplices
    frames = mesh_frames(p, f, mesh_ring_neighbours(p, f, 10))
    cos = np.abs(np.einsum("ij,ij->i", frames[:, :, 2], p / np.linalg.norm(p, axis=1, keepdims=True)))
    angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert angle.mean() <= 0.02 and angle.max() <= 2.0


def test_loaded_mesh_basis_gives_the_same_gradient(thin_torus, tmp_path):
    P, F, _, basis = thin_torus
    path = tmp_path / "torus.npz"
    basis.save(path)
    loaded = eg.SpectralBasis.load(path)
    np.testing.assert_allclose(eg.eigen_gradient(loaded, P[:, 2]), eg.eigen_gradient(basis, P[:, 2]),
                               atol=1e-12)


def test_decimated_cow_is_tangent_and_no_worse_than_mesh_gradient():
    """PyMeshLab's cow decimated to about 2500 vertices (thin legs, horns, ears), truth e_z on
    the vertex normals' planes. Measured: 8.2% (mesh_gradient 15.5%), max |g| 1.02; before the
    mesh's own neighbourhoods, 118.7% and max |g| 18."""
    pymeshlab = pytest.importorskip("pymeshlab")
    import os

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes", "cow.obj"))
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_unreferenced_vertices()
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=5000, preservetopology=True)
    v, f = ms.current_mesh().vertex_matrix(), ms.current_mesh().face_matrix()
    basis = eg.SpectralBasis.from_mesh(v, f, n_eigs=100)
    truth = tangent_part(np.tile(EZ, (len(v), 1)), eg.mesh_vertex_normals(v, f))
    g = eg.eigen_gradient(basis, v[:, 2])
    assert_tangent(basis, g)
    assert np.linalg.norm(g, axis=1).max() <= 1.2
    assert rel_error(g, truth) <= rel_error(eg.mesh_gradient(v, f, v[:, 2]), truth)
