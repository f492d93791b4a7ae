"""Area weights: tangent-plane Voronoi cells against exact planar and spherical Voronoi cells,
and one-third one-ring areas against the mesh's own area."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull, SphericalVoronoi, Voronoi
from scipy.spatial.transform import Rotation

import eigengrad as eg
from eigengrad import shapes
from eigengrad.areas import mesh_vertex_areas, triangle_areas, voronoi_areas
from eigengrad.laplacian import point_geometry

ROTATION = Rotation.from_euler("zyx", [0.7, 0.4, -1.2]).as_matrix()


def into_space(uv):
    """Planar points (m, 2) placed on a tilted plane through (1, -2, 3) in R^3."""
    return np.c_[uv, np.zeros(len(uv))] @ ROTATION.T + [1.0, -2.0, 3.0]


def cloud_areas(points):
    return eg.voronoi_laplacian(points)[1]


# -- point clouds: planar truths -------------------------------------------------------------

def test_square_grid_cells_are_squares():
    a = 0.05
    g = np.arange(-10, 11) * a
    uv = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    areas = cloud_areas(into_space(uv))
    interior = np.abs(uv).max(axis=1) < 8 * a
    np.testing.assert_allclose(areas[interior], a * a, rtol=1e-10)


def test_hexagonal_lattice_cells_are_hexagons():
    a = 0.1
    i, j = np.meshgrid(np.arange(-10, 11), np.arange(-10, 11))
    uv = np.c_[(i + 0.5 * j).ravel() * a, (j * np.sqrt(3) / 2).ravel() * a]
    areas = cloud_areas(into_space(uv))
    interior = np.linalg.norm(uv, axis=1) < 0.6
    np.testing.assert_allclose(areas[interior], np.sqrt(3) / 2 * a * a, rtol=1e-10)


def test_random_planar_cells_equal_scipy_voronoi_cells():
    rng = np.random.default_rng(4)
    uv = rng.uniform(-1.0, 1.0, size=(1500, 2))
    areas = cloud_areas(into_space(uv))
    vor = Voronoi(uv)
    interior = np.flatnonzero(np.abs(uv).max(axis=1) < 0.7)
    exact = np.array([ConvexHull(vor.vertices[vor.regions[vor.point_region[i]]]).volume for i in interior])
    np.testing.assert_allclose(areas[interior], exact, rtol=1e-9)


def test_boundary_cells_of_an_open_patch_are_finite_and_positive():
    g = np.linspace(0.0, 1.0, 15)
    uv = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    areas = cloud_areas(into_space(uv))
    assert np.all(np.isfinite(areas)) and np.all(areas > 0)
    # A closed cell never exceeds the box it is cut by: at most a few spacings squared.
    assert areas.max() < 10 * (g[1] - g[0]) ** 2


# -- point clouds: the sphere ----------------------------------------------------------------

# Measured (default neighbourhoods): icosphere(4) median 0.157%, max 0.197% from the exact
# spherical cells, sum 0.165% under 4 pi; polar 2000 points median 0.185%, max 0.44%, sum 0.23%
# under. Flat cells in tangent planes are a little smaller than the curved ones.
@pytest.mark.parametrize("name, median_bound, max_bound, sum_bound", [
    ("icosphere", 0.002, 0.0025, 0.002),
    ("polar", 0.0025, 0.005, 0.003),
])
def test_sphere_cells_against_spherical_voronoi(icosphere, name, median_bound, max_bound, sum_bound):
    p = icosphere[0] if name == "icosphere" else shapes.sample_sphere(2000, "polar", seed=0)
    areas = cloud_areas(p)
    exact = SphericalVoronoi(p).calculate_areas()
    rel = np.abs(areas / exact - 1.0)
    assert np.median(rel) < median_bound and rel.max() < max_bound
    assert abs(areas.sum() / (4 * np.pi) - 1.0) < sum_bound


def test_cells_are_rotation_invariant_and_scale_with_units():
    p = shapes.sample_sphere(600, "waves", seed=2, spacing="blue") * [1.0, 0.9, 0.7]
    ref = cloud_areas(p)
    np.testing.assert_allclose(cloud_areas(p @ ROTATION.T + [4.0, 0.0, -1.0]), ref, rtol=1e-10)
    for s in (1e3, 1e-3):
        np.testing.assert_allclose(cloud_areas(p * s) / s**2, ref, rtol=1e-10)


def test_first_neighbourhood_size_does_not_change_exact_cells():
    """Cells that fail the security check with 16 neighbours are recomputed from 64: the
    result must not depend on the first neighbourhood's size."""
    p = shapes.sample_sphere(1500, "patches", seed=5, spacing="random")
    geom = point_geometry(p)
    a16 = voronoi_areas(geom.points, geom.tree, geom.frames, k=16)
    a40 = voronoi_areas(geom.points, geom.tree, geom.frames, k=40)
    np.testing.assert_allclose(a16, a40, rtol=1e-10)


# -- meshes ----------------------------------------------------------------------------------

def test_mesh_areas_sum_to_the_mesh_area(icosphere):
    v, f = icosphere
    basis_areas = eg.mesh_laplacian(v, f)[1]
    e1, e2 = v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    total = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum()
    assert basis_areas.sum() == pytest.approx(total, rel=1e-12)
    # The inscribed polyhedron is a little smaller than the sphere.
    assert total < 4 * np.pi and total == pytest.approx(4 * np.pi, rel=0.01)


def test_mesh_areas_of_a_hand_made_mesh():
    # A unit square split along its diagonal, plus a triangle of area 1 on one edge.
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, -2.0, 0.0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [1, 0, 4]])
    np.testing.assert_allclose(triangle_areas(v, f), [0.5, 0.5, 1.0])
    np.testing.assert_allclose(mesh_vertex_areas(v, f), [2 / 3, 1.5 / 3, 1 / 3, 0.5 / 3, 1 / 3])


def test_flat_triangles_get_no_area(small_icosphere):
    """A zero-area sliver adds nothing and is not an error while its vertices keep other triangles."""
    v, f = small_icosphere
    mid = 0.5 * (v[f[0, 0]] + v[f[0, 1]])
    v2 = np.vstack([v, mid])
    f2 = np.vstack([f, [f[0, 0], f[0, 1], len(v)], [len(v), f[0, 1], f[0, 2]]])
    areas = eg.mesh_laplacian(v2, f2)[1]
    np.testing.assert_allclose(areas[: len(v)].sum() + areas[-1], triangle_areas(v2, f2).sum(), rtol=1e-12)
