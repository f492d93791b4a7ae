"""Critical points from eigen-gradients, and the piecewise-linear mesh reference."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

import eigengrad as eg
from eigengrad import shapes
from eigengrad.critical import KINDS, classify_points, merge_clusters
from eigengrad.links import link_index, tangent_fans
from eigengrad.mesh_topology import euler_characteristic, mesh_edges


@pytest.fixture(scope="module")
def polar_cloud():
    """Non-uniform random sphere (5:1 density) and its Voronoi-Laplace basis."""
    p = shapes.sample_sphere(1500, "polar", seed=1)
    return p, eg.SpectralBasis.from_points(p, n_eigs=60)


@pytest.fixture(scope="module")
def ico_basis(small_icosphere):
    v, _ = small_icosphere
    return eg.SpectralBasis.from_points(v, n_eigs=60)


def xyz(p):
    return p[:, 0] * p[:, 1] * p[:, 2]


def _xyz_truth():
    """Analytic critical points of xyz on the unit sphere: 8 extrema at (+-1,+-1,+-1)/sqrt 3
    (maximum where the product of signs is positive) and 6 saddles at +-e_i."""
    s = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    ext = s / np.sqrt(3)
    ext_codes = np.where(s.prod(axis=1) > 0, 3, 1)
    sad = np.vstack([np.eye(3), -np.eye(3)])
    return np.vstack([ext, sad]), np.concatenate([ext_codes, np.full(6, 2)])


@pytest.mark.parametrize("which", ["icosphere", "polar"])
def test_xyz_has_4_maxima_4_minima_6_saddles_at_the_right_places(which, ico_basis, polar_cloud):
    basis = ico_basis if which == "icosphere" else polar_cloud[1]
    p = basis.points
    cp = eg.critical_points(basis, xyz(p))
    assert (cp.count("maximum"), cp.count("minimum"), cp.count("saddle")) == (4, 4, 6)
    assert cp.euler_characteristic == 2
    truth, codes = _xyz_truth()
    d, j = cKDTree(cp.positions).query(truth)
    spacing = basis.geometry.local_spacing.mean()
    assert d.max() < spacing  # each analytic point has a computed one within a spacing
    assert np.unique(j).size == 14
    np.testing.assert_array_equal(cp.codes[j], codes)
    np.testing.assert_array_equal(cp.kinds, KINDS[cp.codes])
    assert set(cp.kinds) == {"minimum", "saddle", "maximum"}


def test_result_fields_are_consistent(ico_basis):
    p = ico_basis.points
    cp = eg.critical_points(ico_basis, xyz(p))
    n = p.shape[0]
    assert cp.magnitude.shape == (n,) and cp.labels.shape == (n,)
    np.testing.assert_array_equal(np.flatnonzero(cp.labels), np.sort(cp.indices))
    np.testing.assert_array_equal(cp.labels[cp.indices], cp.codes)
    np.testing.assert_array_equal(cp.positions, p[cp.indices])
    np.testing.assert_allclose(cp.magnitude, eg.eigen_gradient_magnitude(ico_basis, xyz(p)))
    # Every point the paper's rule reports is the smallest magnitude among its 10 neighbours.
    paper = eg.critical_points(ico_basis, xyz(p), rule="magnitude")
    nb = ico_basis.geometry.knn_idx[paper.indices]
    assert np.all(paper.magnitude[paper.indices][:, None] <= paper.magnitude[nb])
    # The index rule's points have a nonzero piecewise-linear index of F on their fans; F is the
    # adaptive reconstruction by default, the K1-term one for an explicit K1.
    geom = ico_basis.geometry
    fans = tangent_fans(geom.points, geom.frames, geom.knn_idx, geom.tree)
    F, scale = eg.adaptive_reconstruction(ico_basis, xyz(p))
    labels, _ = link_index(F, fans)
    np.testing.assert_array_equal(labels[cp.indices], cp.codes)
    assert cp.scale.summary() == scale.summary()
    np.testing.assert_array_equal(cp.scale.weights, scale.weights)
    explicit = eg.critical_points(ico_basis, xyz(p), n_function=40)
    labels, _ = link_index(ico_basis.reconstruct(xyz(p), 40), fans)
    np.testing.assert_array_equal(labels[explicit.indices], explicit.codes)
    assert explicit.scale is None


def test_matches_the_mesh_reference_on_the_icosphere(small_icosphere, ico_basis):
    v, f = small_icosphere
    values = xyz(v)
    ref = eg.mesh_critical_points(v, f, values)
    cp = eg.critical_points(ico_basis, values)
    assert len(ref) == len(cp) == 14
    d, j = cKDTree(cp.positions).query(ref.positions)
    # Both are vertices near the same analytic point: within one mean neighbour spacing.
    assert d.max() < ico_basis.geometry.local_spacing.mean()
    assert np.unique(j).size == 14
    np.testing.assert_array_equal(cp.codes[j], ref.codes)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_fewer_eigenvectors_simplify_a_noisy_function_keeping_euler(polar_cloud, seed):
    p, basis = polar_cloud
    noisy = xyz(p) + 0.1 * np.random.default_rng(seed).normal(size=p.shape[0])
    counts = []
    for k1 in (60, 49, 36, 25, 16, 9, 4, 2):
        cp = eg.critical_points(basis, noisy, n_function=k1)
        assert cp.euler_characteristic == 2, (k1, cp.count("maximum"), cp.count("saddle"), cp.count("minimum"))
        counts.append(len(cp))
    assert all(a >= b for a, b in zip(counts, counts[1:])), counts
    assert counts[-1] == 2  # the two-eigenvector reconstruction is linear: one max, one min


def test_unit_free(polar_cloud):
    p, basis = polar_cloud
    cp = eg.critical_points(basis, xyz(p))
    scaled = eg.SpectralBasis.from_points(250.0 * p + 7.0, n_eigs=60)
    cp2 = eg.critical_points(scaled, 1e4 * xyz(p) - 3.0)
    np.testing.assert_array_equal(np.sort(cp.indices), np.sort(cp2.indices))


def test_rigid_pose_reuses_the_basis(polar_cloud):
    from scipy.spatial.transform import Rotation

    p, basis = polar_cloud
    rot = Rotation.from_euler("xyz", [0.3, -0.7, 1.1]).as_matrix()
    pose = p @ rot.T + np.array([2.0, 0.0, -1.0])
    cp = eg.critical_points(basis, xyz(p))
    cp_pose = eg.critical_points(basis, xyz(p), points=pose)
    np.testing.assert_array_equal(np.sort(cp.indices), np.sort(cp_pose.indices))
    np.testing.assert_allclose(cp_pose.positions, pose[cp_pose.indices])


def test_constant_function_has_no_critical_points(ico_basis):
    n = ico_basis.n_points
    for value in (0.0, 3.5):
        cp = eg.critical_points(ico_basis, np.full(n, value))
        assert len(cp) == 0 and cp.indices.shape == (0,) and cp.positions.shape == (0, 3)
        assert not cp.labels.any()
    # One eigenvector keeps only the mean: flat, so nothing either.
    assert len(eg.critical_points(ico_basis, xyz(ico_basis.points), n_function=1)) == 0


def test_bad_input(ico_basis):
    n = ico_basis.n_points
    f = xyz(ico_basis.points)
    with pytest.raises(ValueError, match="NaN"):
        bad = f.copy()
        bad[5] = np.nan
        eg.critical_points(ico_basis, bad)
    with pytest.raises(ValueError, match=f"{n}"):
        eg.critical_points(ico_basis, f[:-3])
    with pytest.raises(ValueError, match="one function"):
        eg.critical_points(ico_basis, np.stack([f, f], axis=1))
    with pytest.raises(ValueError, match="n_function"):
        eg.critical_points(ico_basis, f, n_function=0)
    with pytest.raises(ValueError, match="k"):
        eg.critical_points(ico_basis, f, k=0)
    with pytest.raises(ValueError, match="at least 5"):
        eg.critical_points(ico_basis, f, k=4)
    with pytest.raises(ValueError, match="shape"):
        eg.critical_points(ico_basis, f, points=ico_basis.points[:-1])
    with pytest.raises(ValueError, match="rule must be one of .*'gradient'"):
        eg.critical_points(ico_basis, f, rule="gradient")


@pytest.mark.slow
def test_figure7_every_mesh_critical_point_recovered(icosphere):
    """Figure 7: 2562 points, f = sin(theta) sin(6 theta) sin(2 phi), 250 eigenvectors."""
    v, faces = icosphere
    f, _ = shapes.spherical_function_fig7(v)
    basis = eg.SpectralBasis.from_points(v, n_eigs=250)
    cp = eg.critical_points(basis, f)
    ref = eg.mesh_critical_points(v, faces, f)
    assert (ref.count("maximum"), ref.count("saddle"), ref.count("minimum")) == (12, 22, 12)
    assert len(cp) == len(ref)
    d, j = cKDTree(cp.positions).query(ref.positions)
    assert d.max() <= 0.14
    assert np.unique(j).size == len(ref)  # one-to-one, hence no spurious point
    np.testing.assert_array_equal(cp.codes[j], ref.codes)


def _fig7_noisy(v, seed):
    f, _ = shapes.spherical_function_fig7(v)
    return f + 0.1 * np.random.default_rng(seed).normal(size=f.size)


@pytest.fixture(scope="module")
def fig7_basis(icosphere):
    return eg.SpectralBasis.from_points(icosphere[0], n_eigs=250)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_noisy_figure7_keeps_euler_and_never_grows(icosphere, fig7_basis, seed):
    """Figure 7's function plus noise (sd 0.1, amplitude 0.9): the index rule keeps the Euler sum
    at every K1 and the set never grows (how the literal rule does on it is in the report)."""
    f = _fig7_noisy(icosphere[0], seed)
    counts = []
    for k1 in (250, 200, 150, 100, 64, 49, 25, 16, 9, 4):
        cp = eg.critical_points(fig7_basis, f, n_function=k1)
        assert cp.euler_characteristic == 2, (k1, cp.count("maximum"), cp.count("saddle"), cp.count("minimum"))
        counts.append(len(cp))
    assert all(a >= b for a, b in zip(counts, counts[1:])), counts


def test_merge_clusters_keeps_the_net_index():
    # Points 0..5 on a line, each linked to the next; 10 and 11 far away (not linked).
    n = 12
    nbr = np.array([[max(i - 1, 0), min(i + 1, 5)] if i < 6 else [i, i] for i in range(n)])
    magnitude = np.linspace(1.0, 2.0, n)
    magnitude[3] = 0.1
    # Cluster {1, 2, 3}: minimum, saddle, minimum (net +1); {10}: saddle; {11}: monkey saddle.
    idx = np.array([1, 2, 3, 10, 11])
    codes = np.array([1, 2, 1, 2, 2])
    mult = np.array([1, 1, 1, 1, 2])
    out, out_codes, out_mult = merge_clusters(idx, codes, mult, nbr, magnitude)
    np.testing.assert_array_equal(out, [3, 10, 11])  # the minimum of smallest magnitude
    np.testing.assert_array_equal(out_codes, [1, 2, 2])
    np.testing.assert_array_equal(out_mult, [1, 1, 2])
    # A saddle beside an extremum (net 0) cancels; two saddles make one of multiplicity 2.
    out, _, _ = merge_clusters(np.array([1, 2]), np.array([3, 2]), np.array([1, 1]), nbr, magnitude)
    assert out.size == 0
    out, out_codes, out_mult = merge_clusters(np.array([4, 5]), np.array([2, 2]), np.array([1, 1]), nbr, magnitude)
    np.testing.assert_array_equal(out, [4])
    np.testing.assert_array_equal(out_codes, [2])
    np.testing.assert_array_equal(out_mult, [2])


def test_mesh_basis_uses_the_mesh_rings(small_icosphere):
    v, faces = small_icosphere
    basis = eg.SpectralBasis.from_mesh(v, faces, n_eigs=60)
    noisy = xyz(v) + 0.1 * np.random.default_rng(5).normal(size=v.shape[0])
    for k1 in (60, 25, 9):
        cp = eg.critical_points(basis, noisy, n_function=k1)
        ref = eg.mesh_critical_points(v, faces, basis.reconstruct(noisy, k1))
        assert cp.euler_characteristic == ref.euler_characteristic == 2
        # Merging only removes or keeps the mesh reference's points, never adds one.
        assert set(cp.indices) <= set(ref.indices)


def test_points_on_an_open_boundary_are_never_critical():
    rng = np.random.default_rng(2)
    u, w = np.meshgrid(np.linspace(-1, 1, 30), np.linspace(-1, 1, 30))
    sheet = np.column_stack([u.ravel(), w.ravel(), np.zeros(u.size)])
    sheet[:, :2] += rng.uniform(-0.01, 0.01, (u.size, 2))
    basis = eg.SpectralBasis.from_points(sheet, n_eigs=30)
    f = -(sheet[:, 0] ** 2 + sheet[:, 1] ** 2)  # one maximum at the centre, lowest on the border
    border = np.abs(sheet[:, :2]).max(axis=1) > 0.95
    for k1 in (30, 10):
        cp = eg.critical_points(basis, f, n_function=k1)
        # Only the maximum of the reconstruction F, near the centre; nothing on the border,
        # where the paper's rule read literally finds saddles at K1 = 10 (F is flat across it).
        assert cp.indices.tolist() == [int(np.argmax(basis.reconstruct(f, k1)))]
        assert cp.kinds.tolist() == ["maximum"]
        assert np.linalg.norm(cp.positions[0, :2]) < 0.2
        assert not border[cp.indices].any()
    assert np.any(border[eg.critical_points(basis, f, n_function=10, rule="magnitude").indices])


# -- the mesh reference on hand-built meshes ---------------------------------------------------

def octahedron():
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                  [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return v, f


def hexagonal_bipyramid():
    ang = np.arange(6) * np.pi / 3
    ring = np.stack([np.cos(ang), np.sin(ang), 0 * ang], 1)
    v = np.vstack([ring, [[0, 0, 1], [0, 0, -1]]])
    f = [[i, (i + 1) % 6, 6] for i in range(6)] + [[(i + 1) % 6, i, 7] for i in range(6)]
    return v, np.array(f)


def torus(n_major=24, n_minor=12, R=2.0, r=0.7):
    a, b = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    u, w = 2 * np.pi * a / n_major, 2 * np.pi * b / n_minor
    v = np.stack([(R + r * np.cos(w)) * np.cos(u), (R + r * np.cos(w)) * np.sin(u), r * np.sin(w)], -1).reshape(-1, 3)
    idx = lambda i, j: (i % n_major) * n_minor + (j % n_minor)  # noqa: E731
    f = []
    for i in range(n_major):
        for j in range(n_minor):
            f += [[idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], [idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]]
    return v, np.array(f)


def test_octahedron_height_has_one_max_one_min():
    v, f = octahedron()
    cp = eg.mesh_critical_points(v, f, v[:, 2])
    assert cp.indices.tolist() == [5, 4] or sorted(cp.indices.tolist()) == [4, 5]
    assert cp.labels[4] == 3 and cp.labels[5] == 1
    assert cp.euler_characteristic == euler_characteristic(v, f) == 2


def test_monkey_saddles_count_with_multiplicity():
    v, f = hexagonal_bipyramid()
    values = np.array([1.0, -1, 1, -1, 1, -1, 0, 0])
    cp = eg.mesh_critical_points(v, f, values)
    assert cp.count("maximum") == 3 and cp.count("minimum") == 3 and cp.count("saddle") == 2
    saddles = cp.indices[cp.codes == 2]
    assert sorted(saddles.tolist()) == [6, 7]
    np.testing.assert_array_equal(cp.multiplicity[cp.codes == 2], [2, 2])
    assert cp.euler_characteristic == 2  # 3 - 2 * 2 + 3


def test_torus_height_function():
    v, f = torus()
    tilted = v[:, 0] + 0.1 * v[:, 2]  # a generic height on a torus lying flat: 1 max, 2 saddles, 1 min
    cp = eg.mesh_critical_points(v, f, tilted)
    assert euler_characteristic(v, f) == 0
    assert (cp.count("maximum"), cp.count("saddle"), cp.count("minimum")) == (1, 2, 1)
    assert cp.euler_characteristic == 0


def test_mesh_reference_ties_and_constants():
    v, f = octahedron()
    assert len(eg.mesh_critical_points(v, f, np.zeros(6))) == 0
    # Ties broken by index: f = 0 except one vertex, still a consistent Morse count.
    values = np.zeros(6)
    values[4] = 1.0
    assert eg.mesh_critical_points(v, f, values).euler_characteristic == 2
    with pytest.raises(ValueError, match="NaN"):
        eg.mesh_critical_points(v, f, np.array([0, 1, 2, np.nan, 4, 5.0]))
    with pytest.raises(ValueError, match="6"):
        eg.mesh_critical_points(v, f, np.zeros(5))


def test_mesh_edges_of_a_closed_mesh():
    v, f = octahedron()
    edges, opposite, counts = mesh_edges(f)
    assert edges.shape == (12, 2) and np.all(counts == 2) and np.all(opposite >= 0)
    # Each opposite vertex forms a face with its edge.
    faces = {tuple(sorted(t)) for t in f.tolist()}
    for (a, b), (c, d) in zip(edges.tolist(), opposite.tolist()):
        assert tuple(sorted((a, b, c))) in faces and tuple(sorted((a, b, d))) in faces


def test_classifiers_agree_on_a_nondegenerate_function(ico_basis):
    geom = ico_basis.geometry
    f = xyz(ico_basis.points)
    cp = eg.critical_points(ico_basis, f)
    recon = ico_basis.reconstruct(f)
    for method in ("hessian", "ring"):
        codes, _ = classify_points(geom.points, geom.frames, geom.knn_idx, recon, cp.indices, method)
        np.testing.assert_array_equal(codes, cp.codes)
    with pytest.raises(ValueError, match="classify"):
        classify_points(geom.points, geom.frames, geom.knn_idx, recon, cp.indices, "other")


def test_pymeshlab_bone_agrees_with_its_mesh_reference():
    """A real scan: the bone's vertices as a cloud, its height plus noise, at three scales."""
    pymeshlab = pytest.importorskip("pymeshlab")
    import os

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes", "bone.ply"))
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_unreferenced_vertices()
    v = ms.current_mesh().vertex_matrix().astype(np.float64)
    faces = ms.current_mesh().face_matrix().astype(np.int64)
    basis = eg.SpectralBasis.from_points(v, n_eigs=100)
    axis = int(np.argmax(np.ptp(v, axis=0)))
    f = (v[:, axis] - v[:, axis].min()) / np.ptp(v[:, axis]) + 0.02 * np.random.default_rng(0).normal(size=v.shape[0])
    spacing = basis.geometry.local_spacing.mean()
    for k1 in (100, 25, 6):
        cp = eg.critical_points(basis, f, n_function=k1)
        ref = eg.mesh_critical_points(v, faces, basis.reconstruct(f, k1))
        assert cp.euler_characteristic == ref.euler_characteristic == 2
        assert len(cp) == len(ref)
        d, j = cKDTree(cp.positions).query(ref.positions)
        assert d.max() < 2 * spacing
        np.testing.assert_array_equal(cp.codes[j], ref.codes)
