"""Input as users bring it, through the command a user runs: read exactly or refused with a
clear message, and no output file left behind on failure. Needs only the core (numpy, scipy,
plyfile, trimesh)."""

import os

import numpy as np
import pytest

from eigengrad import cli, meshio, shapes

N_EIGS = "20"


@pytest.fixture(scope="module")
def sphere():
    return shapes.icosphere(2)  # 162 vertices, 320 triangles


@pytest.fixture(scope="module")
def cloud():
    return shapes.sample_sphere(300, seed=3)


def run(capsys, *argv):
    status = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def write_xyz(path, points, header=None, nan_rows=()):
    lines = [] if header is None else [header]
    for i, p in enumerate(points):
        lines.append("nan nan nan" if i in nan_rows else " ".join(repr(float(c)) for c in p))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_off(path, vertices, faces, nan_rows=()):
    lines = ["OFF", f"{len(vertices)} {len(faces)} 0"]
    lines += ["nan 0 0" if i in nan_rows else " ".join(repr(float(c)) for c in v) for i, v in enumerate(vertices)]
    lines += ["3 " + " ".join(str(int(i)) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def assert_refused(status, out, err, folder, *parts):
    assert status == 1 and out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("eigengrad: error: ")
    for part in parts:
        assert part in err, (part, err)
    assert not [name for name in os.listdir(folder) if name.endswith(".ply") and name.startswith(("out", "."))]


# -- NaN rows: refused, naming them; never a vertex dropped ----------------------------------

def test_nan_rows_of_an_xyz_file_are_refused_naming_them(tmp_path, capsys, cloud):
    path = write_xyz(tmp_path / "scan.xyz", cloud, nan_rows=(17, 203))
    status, out, err = run(capsys, "gradient", path, "-o", tmp_path / "out.ply", "--n-eigs", N_EIGS, "-q")
    assert_refused(status, out, err, tmp_path, "2 of its 300 vertices hold NaN or Inf", "rows [17, 203]",
                   "file lines [18, 204]")


def test_a_nan_vertex_of_an_off_mesh_is_refused_naming_it(tmp_path, capsys, sphere):
    v, f = sphere
    path = write_off(tmp_path / "mesh.off", v, f, nan_rows=(40,))
    status, out, err = run(capsys, "critical", path, "-o", tmp_path / "out.ply", "--n-eigs", N_EIGS, "-q")
    assert_refused(status, out, err, tmp_path, "1 of its 162 vertices hold NaN or Inf", "rows [40]")


def test_nan_in_a_ply_vertex_is_refused(tmp_path, capsys, sphere):
    v, f = sphere
    path = tmp_path / "mesh.ply"
    meshio.write_ply(path, v, f)
    data = bytearray(path.read_bytes())
    start = data.index(b"end_header\n") + len(b"end_header\n")
    data[start + 24 * 7:start + 24 * 7 + 8] = np.float64(np.nan).tobytes()  # x of vertex 7
    path.write_bytes(bytes(data))
    status, out, err = run(capsys, "gradient", path, "-o", tmp_path / "out.ply", "--n-eigs", N_EIGS, "-q")
    assert_refused(status, out, err, tmp_path, "rows [7]")


# -- a header line: skipped, never a point ---------------------------------------------------

def test_an_xyz_header_line_is_skipped_and_the_result_is_the_headerless_files(tmp_path, capsys, cloud):
    plain = write_xyz(tmp_path / "plain.xyz", cloud)
    headed = write_xyz(tmp_path / "headed.xyz", cloud, header="x y z")
    assert run(capsys, "gradient", plain, "-o", tmp_path / "plain.ply", "--n-eigs", N_EIGS, "-q")[0] == 0
    status, out, _ = run(capsys, "gradient", headed, "-o", tmp_path / "headed.ply", "--n-eigs", N_EIGS)
    assert status == 0 and "300 points" in out and "skipped the header line 1 ('x y z')" in out
    a, b = meshio.read_geometry(tmp_path / "plain.ply"), meshio.read_geometry(tmp_path / "headed.ply")
    assert b.n_points == 300 and not np.any(np.all(b.points == 0, axis=1))
    np.testing.assert_array_equal(a.points, b.points)
    for name in ("eigengrad_gradient_x", "eigengrad_magnitude"):
        np.testing.assert_array_equal(a.scalars[name], b.scalars[name])


def test_header_names_extra_columns_that_become_sources(tmp_path, capsys, cloud):
    path = tmp_path / "scan.xyz"
    table = np.column_stack([cloud, cloud[:, 0] * 2.0])
    path.write_text("x y z heat\n" + "\n".join(" ".join(repr(float(c)) for c in row) for row in table) + "\n")
    status, _, _ = run(capsys, "gradient", path, "-o", tmp_path / "out.ply", "--source", "heat",
                       "--n-eigs", N_EIGS, "-q")
    assert status == 0
    g = meshio.read_geometry(path)
    np.testing.assert_array_equal(g.scalars["heat"], cloud[:, 0] * 2.0)


@pytest.mark.parametrize("text, message", [
    ("x y z\n0 0 0\n1 0 0\nabc 1 0\n", "line 4 is not numbers: 'abc 1 0'"),
    ("0 0 0\n1 0\n0 1 0\n", "line 2 has 2 numbers where line 1 has 3"),
    ("0 0\n1 0\n0 1\n1 1\n", "2 columns per line; an .xyz file needs x y z"),
    ("# only a comment\n\n", "holds no points"),
    ("x y z\n", "no points after its header"),
    ("1 y 3\n0 0 0\n", "line 1 mixes numbers and words"),
])
def test_bad_xyz_files_are_refused_naming_the_line(tmp_path, capsys, text, message):
    path = tmp_path / "scan.xyz"
    path.write_text(text)
    status, out, err = run(capsys, "gradient", path, "-o", tmp_path / "out.ply", "-q")
    assert_refused(status, out, err, tmp_path, message)


@pytest.mark.parametrize("name, content, message", [
    ("empty.xyz", b"", "the file is empty"),
    ("scan.txt", b"0 0 0\n1 0 0\n", "unknown format 'txt'"),
    ("binary.xyz", b"\xff\xfe\x00\x01" * 20, "not a text file"),
    ("broken.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n", "cannot read"),
    ("notply.ply", b"solid x\n", "not a PLY file"),
    ("broken.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n", "cannot read"),
    ("broken.stl", b"\x00" * 30, "cannot read"),
])
def test_bad_files_of_every_reader_are_refused(tmp_path, capsys, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    status, out, err = run(capsys, "gradient", path, "-o", tmp_path / "out.ply", "-q")
    assert_refused(status, out, err, tmp_path, message)


# -- repeated points: computed once, every row gets its twin's result --------------------------

def test_repeated_rows_get_their_twins_result_and_are_counted_right(tmp_path, capsys, cloud):
    rng = np.random.default_rng(0)
    repeated = rng.choice(cloud.shape[0], size=500, replace=True)
    overlapping = np.vstack([cloud, cloud[repeated]])
    order = rng.permutation(overlapping.shape[0])
    scan = overlapping[order]
    plain = write_xyz(tmp_path / "plain.xyz", cloud)
    doubled = write_xyz(tmp_path / "doubled.xyz", scan)
    assert run(capsys, "gradient", plain, "-o", tmp_path / "plain.ply", "--n-eigs", N_EIGS, "-q")[0] == 0
    status, out, _ = run(capsys, "gradient", doubled, "-o", tmp_path / "doubled.ply", "--n-eigs", N_EIGS)
    assert status == 0
    assert "800 points (300 distinct)" in out and "500 rows repeat the position of another" in out
    result = meshio.read_geometry(tmp_path / "doubled.ply")
    np.testing.assert_array_equal(result.points, scan)  # every input row, in order
    # The distinct points, in order of first appearance, are the plain file's in another order:
    # compare each row with the plain result at the same position.
    reference = meshio.read_geometry(tmp_path / "plain.ply")
    original = np.concatenate([np.arange(300), repeated])[order]
    for name in ("eigengrad_gradient_x", "eigengrad_gradient_y", "eigengrad_gradient_z", "eigengrad_magnitude"):
        np.testing.assert_allclose(result.scalars[name], reference.scalars[name][original], rtol=1e-7,
                                   atol=1e-9 * np.abs(reference.scalars[name]).max())


# -- degenerate faces and loose vertices -----------------------------------------------------

def _mesh_file(path, v, f):
    meshio.write_ply(path, v, f) if str(path).endswith(".ply") else write_off(path, v, f)
    return path


def _assert_result_of_the_good_mesh(capsys, tmp_path, v, f, output):
    """``output`` holds the clean mesh (v, f) and the result the command gives on it."""
    write_off(tmp_path / "good.off", v, f)
    assert run(capsys, "gradient", tmp_path / "good.off", "-o", tmp_path / "good.ply", "--n-eigs", N_EIGS, "-q")[0] == 0
    good, got = meshio.read_geometry(tmp_path / "good.ply"), meshio.read_geometry(output)
    np.testing.assert_array_equal(got.points, v)
    np.testing.assert_array_equal(got.faces, f)
    np.testing.assert_array_equal(got.scalars["eigengrad_magnitude"], good.scalars["eigengrad_magnitude"])


def test_degenerate_triangles_are_dropped_with_a_note(tmp_path, capsys, sphere):
    v, f = sphere
    off = write_off(tmp_path / "bad.off", v, np.vstack([f, [[0, 0, 5]]]))  # a repeated corner
    status, out, _ = run(capsys, "gradient", off, "-o", tmp_path / "bad_out.ply", "--n-eigs", N_EIGS)
    assert status == 0 and "dropped 1 triangle with a repeated corner or no area (first: [320])" in out
    _assert_result_of_the_good_mesh(capsys, tmp_path, v, f, tmp_path / "bad_out.ply")


def test_zero_area_sliver_is_dropped(tmp_path, capsys, sphere):
    v, f = sphere
    a, b = f[0, 0], f[0, 1]
    mid = 0.5 * (v[a] + v[b])
    v2 = np.vstack([v, mid])
    m = v2.shape[0] - 1
    # Split triangle 0 at the midpoint of its edge ab, and add the sliver (a, m, b) of area 0.
    c = f[0, 2]
    f2 = np.vstack([f[1:], [[a, m, c], [m, b, c], [a, m, b]]])
    path = write_off(tmp_path / "sliver.off", v2, f2)
    status, out, _ = run(capsys, "gradient", path, "-o", tmp_path / "out.ply", "--n-eigs", N_EIGS)
    assert status == 0 and f"dropped 1 triangle with a repeated corner or no area (first: [{f2.shape[0] - 1}])" in out
    got = meshio.read_geometry(tmp_path / "out.ply")
    assert got.n_points == v2.shape[0] and got.faces.shape[0] == f2.shape[0] - 1


def test_loose_vertices_name_the_flag_and_clean_computes_on_the_rest(tmp_path, capsys, sphere):
    v, f = sphere
    loose = np.vstack([v, [[3.0, 3.0, 3.0]]])
    path = write_off(tmp_path / "loose.off", loose, f)
    status, out, err = run(capsys, "gradient", path, "-o", tmp_path / "out.ply", "--n-eigs", N_EIGS, "-q")
    assert_refused(status, out, err, tmp_path, "1 vertex lie on no triangle with area (rows [162])", "--clean",
                   "--laplacian points")
    status, out, _ = run(capsys, "gradient", path, "-o", tmp_path / "out.ply", "--n-eigs", N_EIGS, "--clean")
    assert status == 0 and "left out 1 vertex on no triangle with area" in out
    _assert_result_of_the_good_mesh(capsys, tmp_path, v, f, tmp_path / "out.ply")


def test_stl_split_corners_are_one_vertex(tmp_path, capsys, sphere):
    import trimesh

    v, f = sphere
    path = tmp_path / "mesh.stl"
    trimesh.Trimesh(v, f, process=False).export(path)
    got = meshio.read_geometry(path)
    assert got.n_points == v.shape[0] and got.faces.shape == f.shape
    assert run(capsys, "gradient", path, "-o", tmp_path / "out.ply", "--n-eigs", N_EIGS, "-q")[0] == 0


# -- summaries: what is counted and summed, and the mesh's own V - E + F -------------------------

def test_summary_prints_the_mesh_euler_characteristic_of_a_mesh_with_holes(tmp_path, capsys):
    v, f = shapes.icosphere(3)
    # Two holes: drop the triangles around two opposite vertices (V - E + F = 2 - 2 = 0).
    top, bottom = np.argmax(v[:, 2]), np.argmin(v[:, 2])
    keep = ~np.any((f == top) | (f == bottom), axis=1)
    used = np.unique(f[keep])
    renumber = np.full(v.shape[0], -1)
    renumber[used] = np.arange(used.size)
    path = tmp_path / "holes.ply"
    meshio.write_ply(path, v[used], renumber[f[keep]])
    status, out, _ = run(capsys, "critical", path, "-o", tmp_path / "out.ply", "--n-eigs", "30", "--source", "x")
    assert status == 0
    assert "mesh V - E + F = 0" in out and "index sum minima - saddles + maxima = " in out
    assert "Euler characteristic" not in out


# -- cheap checks before the eigensolve ------------------------------------------------------

@pytest.mark.parametrize("options, message", [
    (["--n-function", "30", "--n-eigs", "20"], "n_function (--n-function) must be between 1 and"),
    (["--n-eigs", "400"], "n_eigs (--n-eigs) must be between 2 and 161 for 162 distinct points"),
    (["--k", "200"], "k=200 (--k) neighbours need more than 200 points, got 162"),
])
def test_options_that_cannot_work_are_refused_before_the_eigensolve(tmp_path, capsys, sphere, monkeypatch,
                                                                     options, message):
    from eigengrad import pipeline

    def no_eigensolve(*args, **kwargs):
        raise AssertionError("the eigensolve ran before the options were checked")

    monkeypatch.setattr(pipeline, "build_basis", no_eigensolve)
    path = _mesh_file(tmp_path / "mesh.ply", *sphere)
    status, out, err = run(capsys, "gradient", path, "-o", tmp_path / "out.ply", *options, "-q")
    assert_refused(status, out, err, tmp_path, message)


def test_the_command_reads_and_writes_ply_without_importing_host_libraries(tmp_path, sphere):
    """`pip install eigengrad` then `eigengrad gradient scan.ply -o out.ply`: the file layer
    needs neither PyMeshLab nor Open3D, and does not load them."""
    import subprocess
    import sys

    v, f = sphere
    path = tmp_path / "scan.ply"
    meshio.write_ply(path, v, f)
    script = ("import sys; from eigengrad.cli import main; "
              f"status = main(['gradient', {str(path)!r}, '-o', {str(tmp_path / 'out.ply')!r}, '--n-eigs', '20', '-q']); "
              "print(status, sorted(m for m in ('pymeshlab', 'open3d', 'bpy', 'trimesh') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[0] == "0 []"
    assert meshio.read_geometry(tmp_path / "out.ply").scalars["eigengrad_magnitude"].shape == (162,)


def test_obj_with_a_nan_vertex_and_pts_with_a_count_line(tmp_path, capsys, sphere, cloud):
    v, f = sphere
    lines = [("v nan 0 0" if i == 9 else "v " + " ".join(repr(float(c)) for c in p)) for i, p in enumerate(v)]
    lines += ["f " + " ".join(str(int(i) + 1) for i in t) for t in f]
    obj = tmp_path / "mesh.obj"
    obj.write_text("\n".join(lines) + "\n")
    status, out, err = run(capsys, "gradient", obj, "-o", tmp_path / "out.ply", "-q")
    assert_refused(status, out, err, tmp_path, "1 of its 162 vertices hold NaN or Inf at rows [9]")
    pts = tmp_path / "scan.pts"
    pts.write_text(f"{cloud.shape[0]}\n" + "\n".join(" ".join(repr(float(c)) for c in p) for p in cloud) + "\n")
    g = meshio.read_geometry(pts)
    np.testing.assert_array_equal(g.points, cloud)
