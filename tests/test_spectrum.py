"""The spectral basis against the unit sphere's exact spectrum, its defining identities
(D-orthonormality, the kernel, ``-L phi = lambda phi``), its equivariance, and its file format."""

import os
import zipfile

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import eigengrad as eg
from eigengrad import shapes
from eigengrad.laplacian import default_h, point_geometry

# Spherical harmonics of degree l: eigenvalue l (l + 1), multiplicity 2 l + 1.
DEGREES = np.repeat(np.arange(5), 2 * np.arange(5) + 1)  # first 25 eigenpairs
EXACT = (DEGREES * (DEGREES + 1)).astype(float)
# Relative error of the degree-l eigenvalues on the 2562-vertex icosphere with the default h,
# measured for both operators (Voronoi-L / mesh-L): l = 1: 0.26% / 0.22%, l = 2: 1.93% / 1.88%,
# l = 3: 4.49% / 4.31% (the kernel's curvature bias grows like l (l + 1) h). Bounds a little above.
EIGENVALUE_TOLERANCE = {1: 0.003, 2: 0.021, 3: 0.048}


@pytest.fixture(scope="module", params=["points", "mesh"])
def sphere_basis(request, icosphere):
    v, f = icosphere
    if request.param == "points":
        return eg.SpectralBasis.from_points(v, n_eigs=30)
    return eg.SpectralBasis.from_mesh(v, f, n_eigs=30)


@pytest.fixture(scope="module")
def ellipsoid():
    """A non-uniform cloud on an ellipsoid: no symmetry, so no repeated eigenvalues."""
    return shapes.sample_sphere(600, "polar", seed=3, spacing="blue") * [1.0, 0.8, 0.6]


@pytest.fixture(scope="module")
def ellipsoid_basis(ellipsoid):
    return eg.SpectralBasis.from_points(ellipsoid, n_eigs=30)


def d_gram(basis):
    phi = basis.eigenvectors
    return phi.T @ (basis.areas[:, None] * phi)


# -- the unit sphere -------------------------------------------------------------------------

def test_first_16_eigenvalues_of_the_unit_sphere(sphere_basis):
    lam = sphere_basis.eigenvalues[:16]
    assert abs(lam[0]) <= 1e-10 * lam[1]
    for degree, tol in EIGENVALUE_TOLERANCE.items():
        sel = DEGREES[:16] == degree
        rel = np.abs(lam[sel] - EXACT[:16][sel]) / EXACT[:16][sel]
        assert rel.max() <= tol, f"{sphere_basis.kind}: degree {degree} eigenvalues {lam[sel]}"


def test_multiplicities_of_the_unit_sphere(sphere_basis):
    """Each eigenvalue is nearest to l (l + 1) of its own degree: multiplicities 1, 3, 5, 7, 9."""
    lam = sphere_basis.eigenvalues[:25]
    levels = np.arange(8) * np.arange(1, 9)
    nearest = np.argmin(np.abs(lam[:, None] - levels[None, :]), axis=1)
    np.testing.assert_array_equal(nearest, DEGREES)


def test_d_orthonormal(sphere_basis, ellipsoid_basis):
    for basis in (sphere_basis, ellipsoid_basis):
        np.testing.assert_allclose(d_gram(basis), np.eye(basis.n_eigs), rtol=0, atol=1e-8)


def test_constants_span_the_kernel(sphere_basis):
    phi0 = sphere_basis.eigenvectors[:, 0]
    # D-normalised constant, sign-fixed positive.
    np.testing.assert_allclose(phi0, 1.0 / np.sqrt(sphere_basis.areas.sum()), rtol=1e-10)
    assert sphere_basis.eigenvalues[0] <= 1e-10 * sphere_basis.eigenvalues[1]
    assert sphere_basis.eigenvalues[1] > 1.9


def test_eigenvalues_ascending_and_non_negative(sphere_basis, ellipsoid_basis):
    for basis in (sphere_basis, ellipsoid_basis):
        lam = basis.eigenvalues
        assert np.all(lam >= 0) and np.all(np.diff(lam) >= 0)


def test_eigenpairs_of_the_operator(small_icosphere):
    """``-L phi = lambda phi`` for the operator ``voronoi_laplacian`` returns with the paper's
    quadrature, and the basis' eigenvalues are the smallest of that operator's whole spectrum."""
    v = small_icosphere[0]
    basis = eg.SpectralBasis.from_points(v, n_eigs=20)
    L, areas = eg.voronoi_laplacian(v, h=basis.h, quadrature="areas")
    np.testing.assert_array_equal(areas, basis.areas)
    phi, lam = basis.eigenvectors, basis.eigenvalues
    residual = -(L @ phi) - phi * lam
    assert np.abs(residual).max() <= 1e-9 * lam[-1] * np.abs(phi).max()
    full = np.sort(np.linalg.eigvals(-L.toarray()).real)
    np.testing.assert_allclose(full[:20], lam, rtol=1e-9, atol=1e-9 * lam[-1])


def test_attributes(icosphere, sphere_basis):
    v, f = icosphere
    b = sphere_basis
    assert b.n_points == 2562 and b.n_eigs == 30
    assert b.points.shape == (2562, 3) and b.areas.shape == (2562,)
    assert b.eigenvalues.shape == (30,) and b.eigenvectors.shape == (2562, 30)
    np.testing.assert_array_equal(b.points, v)
    if b.kind == "mesh":
        np.testing.assert_array_equal(b.faces, f)
    else:
        assert b.kind == "points" and b.faces is None
    assert b.h == pytest.approx(default_h(point_geometry(v)))
    assert b.geometry.knn_idx.shape == (2562, 10) and b.geometry.frames.shape == (2562, 3, 3)


@pytest.mark.parametrize("solver", ["superlu", "cholespy"])
@pytest.mark.parametrize("n_eigs", [10, 12, 23])
def test_the_smallest_eigenpairs_even_with_repeated_eigenvalues(small_icosphere, solver, n_eigs):
    """The icosphere's levels are clusters of equal eigenvalues (3, 5, 3 + 4, 5 + 4, ...);
    a basis of N pairs holds the N smallest, whatever N and whichever solver."""
    if solver == "cholespy":
        pytest.importorskip("cholespy")
    v = small_icosphere[0]
    dense = eg.SpectralBasis.from_points(v, n_eigs=n_eigs, solver="dense").eigenvalues
    lam = eg.SpectralBasis.from_points(v, n_eigs=n_eigs, solver=solver).eigenvalues
    np.testing.assert_allclose(lam, dense, rtol=1e-8, atol=1e-10 * dense[-1])


# -- reproducibility and solvers -------------------------------------------------------------

def test_two_builds_are_identical(small_icosphere, ellipsoid, ellipsoid_basis):
    v = small_icosphere[0]
    for build in (lambda: eg.SpectralBasis.from_points(v, n_eigs=12),
                  lambda: eg.SpectralBasis.from_points(v, n_eigs=12, solver="superlu")):
        a, b = build(), build()
        np.testing.assert_array_equal(a.eigenvalues, b.eigenvalues)
        np.testing.assert_array_equal(a.eigenvectors, b.eigenvectors)
    again = eg.SpectralBasis.from_points(ellipsoid, n_eigs=30)
    for name in ("areas", "eigenvalues", "eigenvectors"):
        np.testing.assert_array_equal(getattr(again, name), getattr(ellipsoid_basis, name))


@pytest.mark.parametrize("solver", ["dense", "superlu", "cholespy"])
def test_solvers_agree_and_fix_the_same_signs(ellipsoid, ellipsoid_basis, solver):
    if solver == "cholespy":
        pytest.importorskip("cholespy")
    b = eg.SpectralBasis.from_points(ellipsoid, n_eigs=30, solver=solver)
    ref = ellipsoid_basis
    np.testing.assert_allclose(b.eigenvalues, ref.eigenvalues, rtol=1e-8, atol=1e-10 * ref.eigenvalues[-1])
    np.testing.assert_allclose(b.eigenvectors, ref.eigenvectors, rtol=0, atol=1e-6 * np.abs(ref.eigenvectors).max())


def test_permuting_the_points_permutes_the_eigenvectors(ellipsoid, ellipsoid_basis):
    perm = np.random.default_rng(7).permutation(ellipsoid.shape[0])
    b = eg.SpectralBasis.from_points(ellipsoid[perm], n_eigs=30)
    np.testing.assert_allclose(b.eigenvalues, ellipsoid_basis.eigenvalues, rtol=1e-10,
                               atol=1e-12 * b.eigenvalues[-1])
    np.testing.assert_allclose(b.eigenvectors, ellipsoid_basis.eigenvectors[perm], rtol=0,
                               atol=1e-10 * np.abs(b.eigenvectors).max())


# -- equivariance: rotation, translation, units ----------------------------------------------

ROTATION = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix()


@pytest.mark.parametrize("name, move, scale", [
    ("rotated", lambda p: p @ ROTATION.T, 1.0),
    ("translated", lambda p: p + [3.0, -2.0, 5.0], 1.0),
    ("in thousands", lambda p: p * 1000.0, 1000.0),
    ("in thousandths", lambda p: p * 1e-3, 1e-3),
])
def test_rigid_motions_and_units(ellipsoid, ellipsoid_basis, name, move, scale):
    """Eigenvalues scale by 1/s^2, areas by s^2, eigenvectors by 1/s (D-orthonormality);
    a rigid motion changes nothing. Measured: every difference below 3e-13 relative."""
    ref = ellipsoid_basis
    b = eg.SpectralBasis.from_points(move(ellipsoid), n_eigs=30)
    np.testing.assert_allclose(b.eigenvalues * scale**2, ref.eigenvalues, rtol=1e-10, atol=1e-12 * ref.eigenvalues[-1])
    np.testing.assert_allclose(b.areas / scale**2, ref.areas, rtol=1e-10)
    np.testing.assert_allclose(b.eigenvectors * scale, ref.eigenvectors, rtol=0,
                               atol=1e-10 * np.abs(ref.eigenvectors).max())
    np.testing.assert_allclose(d_gram(b), np.eye(30), atol=1e-8)
    assert b.h / scale**2 == pytest.approx(ref.h, rel=1e-12)


# -- disconnected clouds ---------------------------------------------------------------------

def test_two_separated_spheres_have_two_zero_eigenvalues():
    v, f = shapes.icosphere(2)
    two = np.vstack([v, v + [5.0, 0.0, 0.0]])
    n = v.shape[0]
    for basis in (eg.SpectralBasis.from_points(two, n_eigs=10),
                  eg.SpectralBasis.from_mesh(two, np.vstack([f, f + n]), n_eigs=10)):
        lam = basis.eigenvalues
        assert lam[1] <= 1e-10 * lam[2] and lam[2] > 1.9
        np.testing.assert_allclose(d_gram(basis), np.eye(10), atol=1e-8)
        # The kernel: functions constant on each sphere.
        for phi in basis.eigenvectors[:, :2].T:
            assert np.ptp(phi[:n]) <= 1e-10 * np.abs(phi).max()
            assert np.ptp(phi[n:]) <= 1e-10 * np.abs(phi).max()
        # Each sphere's degree-1 level appears twice: 6 eigenvalues near 2 (measured on these
        # 162-vertex spheres: 1.943 Voronoi-L, 1.957 mesh-L).
        np.testing.assert_allclose(lam[2:8], 2.0, rtol=0.035)
        g = eg.eigen_gradient(basis, two[:, 0])
        truth = shapes.surface_gradient(shapes.FUNCTIONS["x"], np.vstack([v, v]))
        assert np.isfinite(g).all()
        # Measured median error: 0.0021 (Voronoi-L), 0.0019 (mesh-L).
        assert np.median(np.linalg.norm(g - truth, axis=1)) < 0.003


# -- reconstruction --------------------------------------------------------------------------

def test_coefficients_and_reconstruction(ellipsoid_basis):
    b = ellipsoid_basis
    phi = b.eigenvectors
    np.testing.assert_allclose(b.coefficients(phi[:, 4]), np.eye(30)[4], atol=1e-10)
    f = phi[:, [1, 7, 20]] @ np.array([2.0, -1.0, 0.5])
    np.testing.assert_allclose(b.reconstruct(f), f, atol=1e-10)
    np.testing.assert_allclose(b.reconstruct(f, n_function=10), phi[:, [1, 7]] @ [2.0, -1.0], atol=1e-10)
    F = np.c_[f, phi[:, 3]]
    np.testing.assert_allclose(b.reconstruct(F, n_function=10), np.c_[b.reconstruct(f, 10), phi[:, 3]], atol=1e-10)


# -- progress --------------------------------------------------------------------------------

def test_progress_reports_every_stage(small_icosphere):
    calls = []
    eg.SpectralBasis.from_points(small_icosphere[0], n_eigs=8, progress=lambda *a: calls.append(a))
    stages = list(dict.fromkeys(c[0] for c in calls))
    assert stages == ["neighbours", "areas", "operator", "eigensolve"]
    for stage in stages:
        mine = [c for c in calls if c[0] == stage]
        assert mine[-1][1] == mine[-1][2] and all(0 <= d <= t for _, d, t in mine)
    prog = eg.Progress()
    eg.SpectralBasis.from_mesh(*small_icosphere, n_eigs=8, progress=prog)
    assert set(prog.timings) == {"neighbours", "operator", "eigensolve"}
    assert all(t >= 0 for t in prog.timings.values())


# -- save / load -----------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["points", "mesh"])
def test_default_solver_returns_eigenpairs_of_the_operator(icosphere, kind):
    """Above the dense solver's size too: ``-L phi = lambda phi`` for the operator that
    ``voronoi_laplacian`` / ``mesh_laplacian`` return with the basis' h (measured residual with
    shift-invert: 2.4e-14 relative)."""
    v, f = icosphere
    if kind == "points":
        basis = eg.SpectralBasis.from_points(v, n_eigs=30)
        L, _ = eg.voronoi_laplacian(v, h=basis.h, quadrature="areas")
    else:
        basis = eg.SpectralBasis.from_mesh(v, f, n_eigs=30)
        L, _ = eg.mesh_laplacian(v, f, h=basis.h, quadrature="areas")
    phi, lam = basis.eigenvectors, basis.eigenvalues
    residual = -(L @ phi) - phi * lam
    assert np.abs(residual).max() <= 1e-8 * lam[-1] * np.abs(phi).max()


@pytest.fixture(scope="module")
def mesh_basis(small_icosphere):
    return eg.SpectralBasis.from_mesh(*small_icosphere, n_eigs=12)


@pytest.mark.parametrize("which", ["points", "mesh"])
def test_save_load_round_trip(tmp_path, ellipsoid_basis, mesh_basis, which):
    b = ellipsoid_basis if which == "points" else mesh_basis
    path = tmp_path / "basis.npz"
    b.save(path)
    c = eg.SpectralBasis.load(path)
    for name in ("points", "areas", "eigenvalues", "eigenvectors"):
        np.testing.assert_array_equal(getattr(c, name), getattr(b, name))
        assert getattr(c, name).dtype == getattr(b, name).dtype
    assert c.kind == b.kind and c.h == b.h and c.d0 == b.d0 and c.fingerprint() == b.fingerprint()
    if b.faces is None:
        assert c.faces is None
    else:
        np.testing.assert_array_equal(c.faces, b.faces)
    f = np.sin(3 * b.points[:, 0]) * b.points[:, 1]
    np.testing.assert_array_equal(eg.eigen_gradient(c, f), eg.eigen_gradient(b, f))
    assert sorted(os.listdir(tmp_path)) == ["basis.npz"]  # no temporary left behind


def test_save_accepts_str_paths_and_overwrites(tmp_path, ellipsoid_basis, mesh_basis):
    path = str(tmp_path / "b.npz")
    mesh_basis.save(path)
    ellipsoid_basis.save(path)
    assert eg.SpectralBasis.load(path).fingerprint() == ellipsoid_basis.fingerprint()


def saved_fields(basis, tmp_path):
    path = tmp_path / "good.npz"
    basis.save(path)
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def test_truncated_file(tmp_path, ellipsoid_basis):
    path = tmp_path / "good.npz"
    ellipsoid_basis.save(path)
    data = path.read_bytes()
    for size in (0, 10, len(data) // 2, len(data) - 1):
        cut = tmp_path / f"cut{size}.npz"
        cut.write_bytes(data[:size])
        with pytest.raises(ValueError, match="not a readable eigengrad basis file"):
            eg.SpectralBasis.load(cut)


def test_foreign_and_missing_files(tmp_path):
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, points=np.zeros((5, 3)), values=np.ones(5))
    with pytest.raises(ValueError, match="not an eigengrad basis file"):
        eg.SpectralBasis.load(foreign)
    text = tmp_path / "notes.npz"
    text.write_text("points: none\n")
    with pytest.raises(ValueError, match="not a readable eigengrad basis file"):
        eg.SpectralBasis.load(text)
    with pytest.raises(ValueError, match="basis file not found"):
        eg.SpectralBasis.load(tmp_path / "absent.npz")
    other_zip = tmp_path / "other.npz"
    with zipfile.ZipFile(other_zip, "w") as z:
        z.writestr("readme.txt", "hello")
    with pytest.raises(ValueError, match="eigengrad basis file"):
        eg.SpectralBasis.load(other_zip)


def test_wrong_version(tmp_path, ellipsoid_basis):
    data = saved_fields(ellipsoid_basis, tmp_path)
    for version in (0, 2, 99):
        data["version"] = np.array(version)
        path = tmp_path / f"v{version}.npz"
        np.savez(path, **data)
        with pytest.raises(ValueError, match=f"format version {version}; this eigengrad reads version 1"):
            eg.SpectralBasis.load(path)


def test_tampered_or_incomplete_files(tmp_path, ellipsoid_basis):
    good = saved_fields(ellipsoid_basis, tmp_path)

    def write(name, **changes):
        data = dict(good, **changes)
        data = {k: v for k, v in data.items() if v is not None}
        path = tmp_path / name
        np.savez(path, **data)
        return path

    moved = good["points"].copy()
    moved[17, 2] += 1e-9
    with pytest.raises(ValueError, match="points do not match its fingerprint"):
        eg.SpectralBasis.load(write("moved.npz", points=moved))
    with pytest.raises(ValueError, match=r"missing fields \['areas'\]"):
        eg.SpectralBasis.load(write("no_areas.npz", areas=None))
    with pytest.raises(ValueError, match="inconsistent shapes"):
        eg.SpectralBasis.load(write("short.npz", eigenvectors=good["eigenvectors"][:, :-1]))
    with pytest.raises(ValueError, match="inconsistent shapes"):
        eg.SpectralBasis.load(write("areas.npz", areas=good["areas"][:-1]))
    bad = good["eigenvectors"].copy()
    bad[3, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite eigenpairs or non-positive areas"):
        eg.SpectralBasis.load(write("nan.npz", eigenvectors=bad))
    areas = good["areas"].copy()
    areas[0] = -1.0
    with pytest.raises(ValueError, match="non-finite eigenpairs or non-positive areas"):
        eg.SpectralBasis.load(write("neg.npz", areas=areas))


def test_save_into_a_missing_folder(tmp_path, mesh_basis):
    with pytest.raises(ValueError, match="does not exist"):
        mesh_basis.save(tmp_path / "absent" / "basis.npz")


def test_saved_file_has_ordinary_permissions(tmp_path, mesh_basis):
    umask = os.umask(0)
    os.umask(umask)
    path = tmp_path / "basis.npz"
    mesh_basis.save(path)
    assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~umask)


def test_save_load_round_trip_with_a_per_point_h(tmp_path, small_icosphere):
    v = small_icosphere[0]
    h = 0.01 * (1.5 + v[:, 2])
    b = eg.SpectralBasis.from_points(v, n_eigs=8, h=h)
    np.testing.assert_array_equal(b.h, h)
    b.save(tmp_path / "b.npz")
    c = eg.SpectralBasis.load(tmp_path / "b.npz")
    np.testing.assert_array_equal(c.h, h)
    np.testing.assert_array_equal(c.eigenvectors, b.eigenvectors)


@pytest.fixture(scope="module")
def unwelded_mesh(small_icosphere):
    """The icosphere with vertex 0 split in two coincident copies (a seam, as in meshes with
    texture seams): a valid mesh whose vertex positions repeat."""
    v, f = small_icosphere
    v2 = np.vstack([v, v[:1]])
    f2 = f.copy()
    around = np.flatnonzero((f2 == 0).any(axis=1))[:2]
    f2[around] = np.where(f2[around] == 0, len(v), f2[around])
    return v2, f2


def test_mesh_basis_with_coincident_vertices_survives_save_and_load(tmp_path, unwelded_mesh):
    v, f = unwelded_mesh
    b = eg.SpectralBasis.from_mesh(v, f, n_eigs=10)
    g = eg.eigen_gradient(b, v[:, 0])
    assert np.isfinite(g).all()
    b.save(tmp_path / "seam.npz")
    c = eg.SpectralBasis.load(tmp_path / "seam.npz")
    np.testing.assert_array_equal(eg.eigen_gradient(c, v[:, 0]), g)


def test_basis_does_not_alias_the_callers_arrays(small_icosphere):
    v, f = small_icosphere
    points, faces = v.copy(), f.copy()
    b = eg.SpectralBasis.from_mesh(points, faces, n_eigs=5)
    fingerprint = b.fingerprint()
    points[0] += 1.0
    faces[0] = faces[1]
    np.testing.assert_array_equal(b.points, v)
    np.testing.assert_array_equal(b.faces, f)
    assert b.fingerprint() == fingerprint


def test_inputs_are_not_modified(small_icosphere):
    v, f = small_icosphere
    points, faces = v.copy(), f.copy()
    F = np.c_[v[:, 0], v[:, 1] ** 2]
    F0 = F.copy()
    b = eg.SpectralBasis.from_mesh(points, faces, n_eigs=8)
    for call in (lambda: eg.eigen_gradient(b, F), lambda: eg.eigen_gradient(b, F, method="paper"),
                 lambda: eg.eigen_gradient(b, F, points=points, smooth_geometry=True),
                 lambda: eg.fit_gradient(points, F), lambda: eg.mesh_gradient(points, faces, F),
                 lambda: eg.laplace_smoothing(points, F), lambda: b.reconstruct(F, 4)):
        call()
        np.testing.assert_array_equal(F, F0)
        np.testing.assert_array_equal(points, v)
        np.testing.assert_array_equal(faces, f)


@pytest.mark.parametrize("field, word", [("faces_out_of_range", "faces"), ("faces_float", "faces"),
                                         ("kind", "kind"), ("h", r"\bh\b"),
                                         ("negative_eigenvalues", "eigenvalues"),
                                         ("unsorted_eigenvalues", "eigenvalues")])
def test_load_checks_every_field(tmp_path_factory, mesh_basis, field, word):
    folder = tmp_path_factory.mktemp("basis")  # a neutral path: the message echoes it
    data = saved_fields(mesh_basis, folder)
    lam = data["eigenvalues"]
    data.update({
        "faces_out_of_range": {"faces": data["faces"] + 10_000},
        "faces_float": {"faces": data["faces"] + 0.5},
        "kind": {"kind": np.array("banana")},
        "h": {"h": np.array(-1.0)},
        "negative_eigenvalues": {"eigenvalues": -lam},
        "unsorted_eigenvalues": {"eigenvalues": lam[::-1].copy()},
    }[field])
    path = folder / "tampered.npz"
    np.savez(path, **data)
    with pytest.raises(ValueError, match=word):
        eg.SpectralBasis.load(path)


# -- cheap checks first ----------------------------------------------------------------------
def _refuse(*_args, **_kwargs):
    raise AssertionError("a costly step ran before the arguments were checked")


@pytest.fixture
def nothing_costly(monkeypatch):
    """The areas, the cotangent companion and every eigensolver replaced by a call that fails
    the test: a ValueError raised below proves the bad argument was caught before them."""
    from eigengrad import spectrum
    from eigengrad.solvers import direct, multilevel

    for module, name in [(spectrum, "voronoi_cells"), (spectrum, "cotan_weights"), (spectrum, "basis_spectrum"),
                         (direct, "eigsh_smallest"), (multilevel, "spread_subsample"),
                         (multilevel, "solve_spectrum")]:
        monkeypatch.setattr(module, name, _refuse)


BAD_BASIS_ARGUMENTS = [
    ({"n_eigs": 162}, r"n_eigs must be between 2 and n - 1 = 161 .*got 162"),
    ({"n_eigs": 2.5}, "n_eigs must be an integer"),
    ({"solver": "lanczos"}, r"solver must be one of .*got 'lanczos'"),
    ({"solver": None}, r"solver must be one of .*got None"),
    ({"h": -1.0}, "h must be a finite positive number, got -1.0"),
    ({"h": "wide"}, "h must be a positive number"),
    ({"h": np.ones(5)}, r"per-point h must be \(162,\)"),
    ({"h": np.full(162, 0.05), "solver": "multilevel"}, "multilevel solver needs a single kernel width"),
    ({"truncation": 2.0}, r"truncation must be in \(0, 1\), got 2.0"),
    ({"truncation": np.nan}, "truncation must be a finite positive number"),
]


@pytest.mark.parametrize("kwargs, message", BAD_BASIS_ARGUMENTS)
@pytest.mark.parametrize("kind", ["points", "mesh"])
def test_a_bad_argument_fails_before_the_areas_and_the_eigensolve(nothing_costly, kind, kwargs, message):
    v, f = shapes.icosphere(2)
    kwargs = {"n_eigs": 10, **kwargs}
    with pytest.raises(ValueError, match=message):
        if kind == "points":
            eg.SpectralBasis.from_points(v, **kwargs)
        else:
            eg.SpectralBasis.from_mesh(v, f, **kwargs)


def test_the_solver_entry_points_check_before_solving(nothing_costly):
    from eigengrad.areas import voronoi_cells
    from eigengrad.laplacian import DEFAULT_TRUNCATION, gaussian_weights
    from eigengrad.solvers import multilevel_spectrum, solve_spectrum

    geom = point_geometry(shapes.icosphere(2)[0])
    areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
    W = gaussian_weights(geom, default_h(geom))
    for kwargs, message in [({"n_eigs": 162}, "n_eigs must be between 2 and n - 1 = 161"),
                            ({"solver": "multilevel"}, "solver must be one of 'auto', 'dense', 'cholespy', "
                                                       "'superlu', 'ritz', got 'multilevel'"),
                            ({"solver": "ritz"}, "solver='ritz' needs the sparse companion"),
                            ({"companion": companion[:10, :10]}, r"companion must be \(162, 162\)")]:
        with pytest.raises(ValueError, match=message):
            solve_spectrum(W, areas, **{"n_eigs": 10, **kwargs})
    with pytest.raises(ValueError, match=r"W must be \(161, 161\)"):
        solve_spectrum(W, areas[:-1], 10)
    h = default_h(geom)
    for args, kwargs, message in [((h, DEFAULT_TRUNCATION, 500), {}, "n_eigs must be between"),
                                  ((np.full(162, h), DEFAULT_TRUNCATION, 10), {}, "single kernel width"),
                                  ((h, 1.5, 10), {}, r"truncation must be in \(0, 1\)"),
                                  ((h, DEFAULT_TRUNCATION, 10), {"coarse_points": 5}, "coarse_points must be"),
                                  ((h, DEFAULT_TRUNCATION, 10), {"corrections": -1}, "corrections must be")]:
        with pytest.raises(ValueError, match=message):
            multilevel_spectrum(geom, areas, *args, **kwargs)


# -- threads ---------------------------------------------------------------------------------
def _blas_threads():
    from threadpoolctl import threadpool_info

    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


@pytest.fixture
def threads_seen_by_the_eigensolve(monkeypatch):
    """Records the BLAS pools' thread counts while the eigensolver runs."""
    from eigengrad.solvers import direct

    seen = []
    solve = direct.eigsh_smallest

    def spy(*args, **kwargs):
        seen.append(_blas_threads())
        return solve(*args, **kwargs)

    monkeypatch.setattr(direct, "eigsh_smallest", spy)
    return seen


def _two_blas_threads():
    """A context with every BLAS pool on two threads (as a library's default would have it)."""
    from threadpoolctl import threadpool_limits

    limits = threadpool_limits(limits=2, user_api="blas")
    if not _blas_threads() or set(_blas_threads()) != {2}:
        limits.restore_original_limits()
        pytest.skip("the BLAS libraries here cannot be set to two threads")
    return limits


def test_blas_runs_on_one_thread_in_the_eigensolve(monkeypatch, small_icosphere, threads_seen_by_the_eigensolve):
    from eigengrad.solvers import threads

    for name in threads.USER_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    with _two_blas_threads():
        eg.SpectralBasis.from_points(small_icosphere[0], 10, solver="superlu")
        after = _blas_threads()
    assert threads_seen_by_the_eigensolve and all(set(t) == {1} for t in threads_seen_by_the_eigensolve)
    assert set(after) == {2}  # restored for the caller's own work


@pytest.mark.parametrize("name", ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"])
def test_a_users_thread_setting_is_respected(monkeypatch, small_icosphere, threads_seen_by_the_eigensolve, name):
    from eigengrad.solvers import threads

    for other in threads.USER_VARIABLES:
        monkeypatch.delenv(other, raising=False)
    monkeypatch.setenv(name, "2")
    with _two_blas_threads():
        eg.SpectralBasis.from_points(small_icosphere[0], 10, solver="superlu")
    assert threads_seen_by_the_eigensolve and all(set(t) == {2} for t in threads_seen_by_the_eigensolve)


def test_own_workers_times_blas_threads_within_the_cores(monkeypatch):
    """The row-block pool (of the two-level solver among others) uses the available cores (or
    the user's OMP_NUM_THREADS), with BLAS on one thread and single-threaded k-d tree queries
    inside it."""
    from eigengrad.solvers import multilevel, threads

    for name in threads.USER_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    pools, inner = [], []

    class Pool(threads.ThreadPoolExecutor):
        def __init__(self, max_workers):
            pools.append(max_workers)
            super().__init__(max_workers=max_workers)

    rows = multilevel.kernel_row_blocks

    def spy(*args, **kwargs):
        inner.append((kwargs.get("workers", -1), _blas_threads()))
        return rows(*args, **kwargs)

    monkeypatch.setattr(threads, "ThreadPoolExecutor", Pool)
    monkeypatch.setattr(multilevel, "kernel_row_blocks", spy)
    cloud = shapes.sample_sphere(3000, "polar", seed=3, spacing="blue")
    eg.SpectralBasis.from_points(cloud, 10, solver="multilevel")
    assert pools and all(1 <= p <= threads.available_cores() for p in pools)
    assert inner and all(w == 1 and set(b) == {1} for w, b in inner)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert threads.worker_count() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", str(10 * threads.available_cores()))
    assert threads.worker_count() == threads.available_cores()


def test_bases_built_in_the_callers_threads_leave_blas_as_the_caller_set_it(monkeypatch, small_icosphere,
                                                                              threads_seen_by_the_eigensolve):
    """Only the main thread sets the (process-wide) limits; bases built in the caller's own
    threads leave BLAS as the caller set it, and are the same bases."""
    from concurrent.futures import ThreadPoolExecutor

    from eigengrad.solvers import threads

    for name in threads.USER_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    v = small_icosphere[0]
    with _two_blas_threads():
        with ThreadPoolExecutor(max_workers=3) as pool:
            bases = list(pool.map(lambda s: eg.SpectralBasis.from_points(v * s, 10, solver="superlu"), [1, 2, 3]))
        assert set(_blas_threads()) == {2}
    assert len(threads_seen_by_the_eigensolve) == 3 and all(set(t) == {2} for t in threads_seen_by_the_eigensolve)
    np.testing.assert_allclose(bases[1].eigenvalues * 4, bases[0].eigenvalues, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(bases[0].eigenvalues, eg.SpectralBasis.from_points(v, 10, solver="superlu").eigenvalues,
                               rtol=1e-10, atol=1e-10)


def test_dense_steps_on_tall_blocks_get_the_cores(monkeypatch):
    """Blocks of BLOCK_BLAS_ELEMENTS entries and more get one BLAS thread per worker, smaller
    ones one thread; a user's own setting is left alone."""
    from eigengrad.solvers import threads

    for name in threads.USER_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    with _two_blas_threads():
        with threads.blas_for_blocks(1000, 10):
            assert set(_blas_threads()) == {1}
        with threads.blas_for_blocks(threads.BLOCK_BLAS_ELEMENTS, 1):
            seen, cores = _blas_threads(), threads.worker_count()
            # (a library built for fewer threads than the cores caps the request)
            assert max(seen) <= cores and min(seen) >= min(2, cores)
        assert set(_blas_threads()) == {2}
        monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
        with threads.blas_for_blocks(1000, 10):
            assert set(_blas_threads()) == {2}


@pytest.mark.parametrize("workers", ["1", "2", "5"])
def test_row_block_products_are_scipys_bit_for_bit(monkeypatch, workers):
    """Row blocks on the workers, column spans of PRODUCT_COLUMNS: every entry the same sum in the
    same order as the sparse product's, for vectors, a few columns and more than one span."""
    from eigengrad import neighbors, scale
    from eigengrad.solvers import threads

    monkeypatch.setenv("OMP_NUM_THREADS", workers)
    monkeypatch.setattr(threads, "PARALLEL_PRODUCT_WORK", 0)  # the workers even on a small cloud
    cloud = shapes.sample_sphere(3000, "uniform", seed=2, spacing="random")
    average = scale.averaging_matrix(neighbors.knn(cloud, 12)[1])
    blocks = threads.RowBlockMatrix(average)
    assert len(blocks.blocks) == min(int(workers), threads.available_cores())
    bounds = [(lo, hi) for lo, hi, _ in blocks.blocks]
    assert bounds[0][0] == 0 and bounds[-1][1] == 3000  # the blocks tile the rows, in order
    assert all(hi == lo for (_, hi), (lo, _) in zip(bounds[:-1], bounds[1:]))
    values = np.random.default_rng(0).standard_normal((3000, 2 * threads.PRODUCT_COLUMNS + 3))
    for x in (values[:, 0], values[:, :4], values, np.asfortranarray(values)):
        np.testing.assert_array_equal(blocks @ x, average @ x)
    with pytest.raises(ValueError, match=r"multiplies arrays of 3000 rows.*got shape \(2999, 4\)"):
        blocks @ values[:-1, :4]
