"""What the front ends share: operator choice, the basis cache, coordinate sources, drawable
segments, progress and atomic output."""

import os

import numpy as np
import pytest
from scipy.spatial import cKDTree

import eigengrad as eg
from eigengrad import pipeline
from eigengrad.fileio import atomic_output
from eigengrad.progress import tqdm_progress


@pytest.fixture(scope="module")
def mesh():
    from eigengrad import shapes

    return shapes.icosphere(2)


# -- operator choice -------------------------------------------------------------------------

def test_build_basis_picks_the_operator(mesh):
    v, f = mesh
    auto_mesh = pipeline.build_basis(v, f, n_eigs=8)
    auto_points = pipeline.build_basis(v, None, n_eigs=8)
    assert auto_mesh.kind == "mesh" and auto_points.kind == "points"
    np.testing.assert_array_equal(auto_mesh.eigenvectors, eg.SpectralBasis.from_mesh(v, f, n_eigs=8).eigenvectors)
    np.testing.assert_array_equal(auto_points.eigenvectors, eg.SpectralBasis.from_points(v, n_eigs=8).eigenvectors)
    assert pipeline.build_basis(v, np.zeros((0, 3), int), n_eigs=8).kind == "points"
    assert pipeline.build_basis(v, f, n_eigs=8, laplacian="points").kind == "points"
    assert pipeline.build_basis(v, f, n_eigs=8, laplacian="Mesh").kind == "mesh"
    h = 0.05
    assert pipeline.build_basis(v, f, n_eigs=8, h=h).h == h


def test_build_basis_bad_operator(mesh):
    v, f = mesh
    with pytest.raises(ValueError, match=r"laplacian must be one of \('auto', 'mesh', 'points'\), got 'cotan'"):
        pipeline.build_basis(v, f, n_eigs=8, laplacian="cotan")
    with pytest.raises(ValueError, match="laplacian='mesh' needs triangles"):
        pipeline.build_basis(v, None, n_eigs=8, laplacian="mesh")


def test_build_basis_reports_progress(mesh):
    calls = []
    pipeline.build_basis(mesh[0], n_eigs=6, progress=lambda *a: calls.append(a))
    assert {c[0] for c in calls} == {"neighbours", "areas", "operator", "eigensolve"}


# -- the cache -------------------------------------------------------------------------------

def test_cache_hits_on_identical_geometry_and_misses_after_a_change(mesh):
    v, f = mesh
    cache = pipeline.BasisCache()
    first = cache.get(v, f, n_eigs=8)
    assert (cache.hits, cache.misses) == (0, 1)
    assert cache.get(v.copy(), f.astype(np.int32), n_eigs=8) is first  # same values, other arrays
    assert (cache.hits, cache.misses) == (1, 1)
    moved = v.copy()
    moved[5, 0] += 1e-9
    changed = cache.get(moved, f, n_eigs=8)
    assert changed is not first and (cache.hits, cache.misses) == (1, 2)
    np.testing.assert_array_equal(changed.points, moved)
    for kw in ({"n_eigs": 9}, {"n_eigs": 8, "laplacian": "points"}, {"n_eigs": 8, "h": 0.05}):
        before = cache.misses
        cache.get(v, f, **kw)
        assert cache.misses == before + 1
    other_faces = f.copy()
    other_faces[[0, 1]] = other_faces[[1, 0]]
    other_faces[0, [1, 2]] = other_faces[0, [2, 1]]  # flipped: another mesh of the same vertices
    before = cache.misses
    cache.get(v, other_faces, n_eigs=8)
    assert cache.misses == before + 1
    assert cache.get(v, None, n_eigs=8).kind == "points"


def test_cache_is_lru_and_bounded(mesh):
    v, _ = mesh
    cache = pipeline.BasisCache(max_entries=2)
    a = cache.get(v, n_eigs=5)
    b = cache.get(v, n_eigs=6)
    assert cache.get(v, n_eigs=5) is a  # a is now the most recent
    cache.get(v, n_eigs=7)  # evicts b
    assert len(cache) == 2
    assert cache.get(v, n_eigs=5) is a
    assert cache.get(v, n_eigs=6) is not b
    cache.clear()
    assert len(cache) == 0


# -- coordinate sources ----------------------------------------------------------------------

def test_coordinate_source(mesh):
    v = mesh[0]
    for name, axis in (("x", 0), ("Y", 1), ("z", 2), ("POSITION_X", 0), ("position_y", 1), ("Position_Z", 2)):
        got = pipeline.coordinate_source(v, name)
        np.testing.assert_array_equal(got, v[:, axis])
        got[0] = 99.0
        assert v[0, axis] != 99.0  # a copy, not a view
    for name in ("w", "", "xy", "position", "temperature"):
        assert pipeline.coordinate_source(v, name) is None
    np.testing.assert_array_equal(pipeline.coordinate_source(v.tolist(), "z"), v[:, 2])


# -- segments --------------------------------------------------------------------------------

def test_gradient_segments_default_length(mesh):
    v = mesh[0]
    g = np.random.default_rng(1).standard_normal(v.shape)
    starts, ends, mags = pipeline.gradient_segments(v, g)
    spacing = cKDTree(v).query(v, k=11)[0][:, 1:].mean()
    lengths = np.linalg.norm(ends - starts, axis=1)
    np.testing.assert_array_equal(starts, v)
    np.testing.assert_allclose(mags, np.linalg.norm(g, axis=1), rtol=1e-14)
    assert lengths.max() == pytest.approx(1.5 * spacing, rel=1e-12)
    np.testing.assert_allclose(lengths / mags, lengths.max() / mags.max(), rtol=1e-12)  # proportional
    cos = np.einsum("ij,ij->i", ends - starts, g) / (lengths * mags)
    np.testing.assert_allclose(cos, 1.0, rtol=1e-12)


def test_gradient_segments_scale_and_units(mesh):
    v = mesh[0]
    g = np.random.default_rng(2).standard_normal(v.shape)
    s, e, _ = pipeline.gradient_segments(v, g, scale=0.3)
    assert np.linalg.norm(e - s, axis=1).max() == pytest.approx(0.3, rel=1e-12)
    # Coordinates in thousands and a function in thousandths: the picture scales with the shape.
    s1, e1, _ = pipeline.gradient_segments(v, g)
    s2, e2, _ = pipeline.gradient_segments(1000 * v, 1e-3 * g)
    np.testing.assert_allclose(e2 - s2, 1000 * (e1 - s1), rtol=1e-10)
    s0, e0, m0 = pipeline.gradient_segments(v, np.zeros_like(v))
    np.testing.assert_array_equal(e0, s0)
    assert np.all(m0 == 0)


def test_gradient_segments_bad_input(mesh):
    v = mesh[0]
    with pytest.raises(ValueError, match=r"gradient must have the points' shape \(162, 3\), got array of shape \(161, 3\)"):
        pipeline.gradient_segments(v, v[:-1])
    bad = v.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="gradient contains NaN or Inf"):
        pipeline.gradient_segments(v, bad)
    for scale in (0, -1.0, np.inf):
        with pytest.raises(ValueError, match="scale must be a finite positive number"):
            pipeline.gradient_segments(v, v, scale=scale)


# -- progress and files ----------------------------------------------------------------------

def test_progress_wraps_callbacks_and_objects():
    seen = []
    prog = eg.Progress(lambda *a: seen.append(a))
    assert eg.Progress.wrap(prog) is prog
    prog.start("stage", total=4)
    prog.update(3)
    prog.update(5)  # clipped at the total
    prog.close()
    assert seen == [("stage", 0, 4), ("stage", 3, 4), ("stage", 4, 4)]
    assert "stage" in prog.timings
    silent = eg.Progress.wrap(None)
    silent.start("x")
    silent.close()


def test_tqdm_progress_callback(capsys):
    pytest.importorskip("tqdm")
    callback = tqdm_progress()
    for stage in ("neighbours", "eigensolve"):
        callback(stage, 0, 2)
        callback(stage, 2, 2)
    err = capsys.readouterr().err
    assert "neighbours" in err and "eigensolve" in err and "100%" in err
    quiet = tqdm_progress(disable=True)
    quiet("areas", 0, 1)
    quiet("areas", 1, 1)
    assert "areas" not in capsys.readouterr().err


def test_atomic_output(tmp_path):
    target = tmp_path / "out.ply"
    with atomic_output(target) as tmp:
        assert tmp.endswith(".ply") and os.path.dirname(tmp) == str(tmp_path)
        with open(tmp, "w") as fh:
            fh.write("new")
    assert target.read_text() == "new"
    with pytest.raises(RuntimeError):
        with atomic_output(target) as tmp:
            with open(tmp, "w") as fh:
                fh.write("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.ply"]
    with pytest.raises(ValueError, match="does not exist"):
        with atomic_output(tmp_path / "absent" / "x.ply"):
            pass


def test_cache_tells_per_point_widths_apart():
    from eigengrad import shapes

    p = shapes.sample_sphere(1100, "uniform", seed=1, spacing="blue")
    h1 = np.full(len(p), 0.01)
    h2 = h1.copy()
    h2[500] = 0.02
    cache = pipeline.BasisCache()
    cache.get(p, None, n_eigs=6, h=h1)
    b = cache.get(p, None, n_eigs=6, h=h2)
    assert cache.misses == 2
    np.testing.assert_array_equal(b.h, h2)


@pytest.mark.parametrize("max_entries", [-1, "x"])
def test_cache_size_must_be_a_non_negative_integer(max_entries):
    with pytest.raises(ValueError, match="max_entries"):
        pipeline.BasisCache(max_entries=max_entries)


def test_coordinate_source_checks_the_points(mesh):
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        pipeline.coordinate_source(mesh[0][:, :2], "z")


# -- shared decisions of the adapters ---------------------------------------------------------

def test_resolve_basis_own_points_other_pose_and_cache(mesh):
    vertices, faces = mesh
    cache = pipeline.BasisCache()
    basis, pose, cached = pipeline.resolve_basis(vertices, faces, cache=cache, n_eigs=10)
    assert pose is None and not cached and basis.n_points == vertices.shape[0]
    again, pose, cached = pipeline.resolve_basis(vertices, faces, cache=cache, n_eigs=10)
    assert again is basis and pose is None and cached
    moved = vertices + np.array([1.0, 2.0, 3.0])
    given, pose, cached = pipeline.resolve_basis(moved, faces, basis=basis)
    assert given is basis and not cached
    np.testing.assert_array_equal(pose, moved)
    with pytest.raises(ValueError, match=f"basis was built on {vertices.shape[0]} points, but the geometry has 5"):
        pipeline.resolve_basis(vertices[:5], basis=basis)
    with pytest.raises(ValueError, match="basis must be an eigengrad.SpectralBasis or None, got str"):
        pipeline.resolve_basis(vertices, basis="basis.npz")


def test_polyline_segments_index_the_set_and_refuse_strangers():
    lines = pipeline.polyline_segments([[5, 7, 9, 5], [2], [2, 3]], [2, 3, 5, 7, 9])
    assert lines.tolist() == [[2, 3], [3, 4], [4, 2], [0, 1]]
    assert pipeline.polyline_segments([], np.zeros(0, int)).shape == (0, 2)
    with pytest.raises(ValueError, match="outside its indices"):
        pipeline.polyline_segments([[2, 4]], [2, 3])


def test_kind_counts_and_summary_count_multiplicities():
    # 7 minima, 17 saddles of which one monkey saddle (multiplicity 2), 7 maxima.
    codes = [1] * 7 + [2] * 17 + [3] * 7
    mult = [1] * 7 + [2] + [1] * 16 + [1] * 7
    counts = pipeline.kind_counts(codes, mult)
    assert counts["counts"] == {eg.schema.Kind.MINIMUM: 7, eg.schema.Kind.SADDLE: 17, eg.schema.Kind.MAXIMUM: 7}
    assert counts["weighted"][eg.schema.Kind.SADDLE] == 18 and counts["index_sum"] == 7 - 18 + 7
    text = pipeline.critical_summary(codes, mult, surface_euler=0)
    assert text == ("31 critical points (7 minima, 17 saddles (18 with multiplicity), 7 maxima); "
                    "index sum minima - saddles + maxima = -4; mesh V - E + F = 0")
    assert pipeline.critical_summary([1], None) == ("1 critical point (1 minimum, 0 saddles, 0 maxima); "
                                                   "index sum minima - saddles + maxima = 1")
