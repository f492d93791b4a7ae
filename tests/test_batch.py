"""``eigengrad batch`` on a local Dask cluster (loopback only): every file gets what
``eigengrad COMMAND`` gives it alone, a corrupt file is reported without stopping the others,
results already there are skipped, and the summary CSV says what happened to each file."""

import csv
import os
import shlex
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from eigengrad import batch, cli, meshio, shapes  # noqa: E402

N_EIGS = "20"
OPTIONS = ["--source", "z", "--n-eigs", N_EIGS]


def _sphere_file(path, n, seed):
    points = shapes.sample_sphere(n, "uniform", seed=seed) * (1.0 + 0.1 * seed)
    meshio.write_ply(str(path), points)
    return points


@pytest.fixture
def scans(tmp_path):
    folder = tmp_path / "scans"
    folder.mkdir()
    for i, n in enumerate((300, 350, 400)):
        _sphere_file(folder / f"scan{i}.ply", n, seed=i)
    (folder / "broken.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 10\nthis is not a ply file\n")
    (folder / "notes.md").write_text("not an input")
    return folder


@pytest.fixture(scope="module")
def cluster():
    """Two single-threaded worker processes on loopback, reached by address as a remote
    cluster would be (the --scheduler path)."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as local:
        yield local


def _by_name(rows):
    return {os.path.basename(row["file"]): row for row in rows}


def test_collect_inputs_from_folder_glob_and_list(scans, tmp_path):
    listed = tmp_path / "files.txt"
    listed.write_text("# two of them\nscans/scan1.ply\n\n" + str(scans / "scan0.ply") + "\n")
    names = [os.path.basename(p) for p in batch.collect_inputs(str(scans))]
    assert names == ["broken.ply", "scan0.ply", "scan1.ply", "scan2.ply"]  # not notes.md
    assert [os.path.basename(p) for p in batch.collect_inputs(str(scans / "scan[12].ply"))] == ["scan1.ply", "scan2.ply"]
    assert [os.path.basename(p) for p in batch.collect_inputs(str(listed))] == ["scan1.ply", "scan0.ply"]
    # Each file once; earlier results are not inputs.
    (scans / "scan0.critical.ply").write_bytes((scans / "scan0.ply").read_bytes())
    both = batch.collect_inputs([str(scans), str(scans / "scan0.ply")])
    assert len(both) == 4 and not any(p.endswith(".critical.ply") for p in both)
    with pytest.raises(ValueError, match="no readable files match"):
        batch.collect_inputs(str(tmp_path / "*.obj"))
    with pytest.raises(ValueError, match="neither a file, a folder"):
        batch.collect_inputs(str(tmp_path / "missing"))


def test_colliding_outputs_are_refused(tmp_path):
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / "scan.ply").write_text("x")
    inputs = batch.collect_inputs([str(tmp_path / "a"), str(tmp_path / "b")])
    with pytest.raises(ValueError, match="would both write"):
        batch.plan_jobs("gradient", inputs, out_dir=str(tmp_path / "out"))
    # Beside their inputs they do not collide.
    assert len(batch.plan_jobs("gradient", inputs)) == 2


def test_per_file_options_are_refused_once(scans):
    with pytest.raises(cli.UsageError, match="names one file's output"):
        batch.run_batch("gradient", str(scans), ["--basis", "x.npz"])
    with pytest.raises(cli.UsageError, match="invalid choice"):
        batch.run_batch("critical", str(scans), ["--rule", "nonsense"])


def test_batch_equals_the_command_file_by_file(scans, tmp_path, cluster):
    out = tmp_path / "out"
    rows = batch.run_batch("critical", str(scans), OPTIONS, out_dir=str(out),
                           scheduler=cluster.scheduler_address, progress=False)
    by_name = _by_name(rows)
    assert [r["status"] for r in rows] == ["failed", "done", "done", "done"]
    assert "broken.ply" in by_name and by_name["broken.ply"]["error"]
    assert not (out / "broken.critical.ply").exists()
    for i in range(3):
        name = f"scan{i}.ply"
        alone = tmp_path / f"alone{i}.ply"
        assert cli.main(["critical", str(scans / name), "-o", str(alone), *OPTIONS, "--quiet"]) == 0
        mine, theirs = meshio.read_geometry(str(out / f"scan{i}.critical.ply")), meshio.read_geometry(str(alone))
        labels = meshio.source_function(mine, "eigengrad_critical")
        np.testing.assert_array_equal(labels, meshio.source_function(theirs, "eigengrad_critical"))
        # A worker runs BLAS on its own number of threads: equal to round-off, not bit for bit.
        magnitude = meshio.source_function(theirs, "eigengrad_magnitude")
        np.testing.assert_allclose(meshio.source_function(mine, "eigengrad_magnitude"), magnitude,
                                   rtol=0, atol=1e-10 * np.abs(magnitude).max())
        row = by_name[name]
        assert row["points"] == mine.n_points == (300, 350, 400)[i]
        assert [row["minima"], row["saddles"], row["maxima"]] == [
            int(np.count_nonzero(labels == code)) for code in (1, 2, 3)]
        # z on a sphere: one minimum and one maximum.
        assert (row["minima"], row["maxima"]) == (1, 1)


def test_pictures_and_the_command_options_reach_every_file(scans, tmp_path, cluster):
    os.remove(scans / "broken.ply")
    out = tmp_path / "pictures"
    rows = batch.run_batch("gradient", str(scans / "scan0.ply"), OPTIONS + ["--view", "front", "--up", "z"],
                           out_dir=str(out), scheduler=cluster.scheduler_address, png=True, progress=False)
    assert [r["status"] for r in rows] == ["done"]
    assert sorted(os.listdir(out)) == ["scan0.gradient.ply", "scan0.gradient.png"]
    assert (out / "scan0.gradient.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="view must be"):
        batch.run_batch("gradient", str(scans), OPTIONS + ["--view", "behind"], png=True)


def test_workers_have_one_blas_thread(cluster):
    from distributed import Client

    with Client(cluster.scheduler_address) as client:
        environments = client.run(lambda: os.environ.get("OPENBLAS_NUM_THREADS"))
    assert set(environments.values()) == {"1"}


def test_command_line_resumes_and_writes_the_summary(scans, tmp_path, cluster, capsys):
    summary = tmp_path / "summary.csv"
    argv = ["batch", "jacobi", str(scans), "--source", "x", "--second-source", "y", "--n-eigs", N_EIGS,
            "--summary", str(summary), "--scheduler", cluster.scheduler_address, "--quiet"]
    assert cli.main(argv) == cli.EXIT_ERROR  # one file failed
    assert "broken.ply" in capsys.readouterr().err
    with open(summary, newline="") as fh:
        first = list(csv.DictReader(fh))
    assert tuple(first[0].keys()) == batch.SUMMARY_FIELDS
    assert [r["status"] for r in first] == ["failed", "done", "done", "done"]
    written = {name: os.path.getmtime(scans / f"{name}.jacobi.ply") for name in ("scan0", "scan1", "scan2")}
    assert all(int(r["jacobi_points"]) > 0 for r in first[1:])

    # Second run: the three results are there and are not recomputed; the broken file is tried again.
    (scans / "scan1.jacobi.ply").unlink()
    assert cli.main(argv) == cli.EXIT_ERROR
    with open(summary, newline="") as fh:
        second = list(csv.DictReader(fh))
    assert [r["status"] for r in second] == ["failed", "skipped", "done", "skipped"]
    assert os.path.getmtime(scans / "scan0.jacobi.ply") == written["scan0"]
    # A skipped file still reports what its result holds.
    assert [r["jacobi_points"] for r in second] == [r["jacobi_points"] for r in first]


def _readme_batch_line():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = text[text.index("### Many files"):]
    block = section[section.index("```sh") + 5:]
    return block[:block.index("```")].strip()


def test_readme_example_on_the_default_local_cluster(scans, tmp_path, monkeypatch):
    """README.md's batch example as written, on the default local cluster, in a folder that
    holds its scans/ (the corrupt one left out)."""
    os.remove(scans / "broken.ply")
    monkeypatch.chdir(scans.parent)
    line = _readme_batch_line()
    argv = shlex.split(line)
    assert argv[:3] == ["eigengrad", "batch", "critical"]
    assert cli.main(argv[1:] + ["--workers", "2", "--quiet"]) == cli.EXIT_OK
    out = scans.parent / "results"
    assert sorted(os.listdir(out)) == ["eigengrad-batch-critical.csv", "scan0.critical.ply",
                                       "scan1.critical.ply", "scan2.critical.ply"]
    with open(out / "eigengrad-batch-critical.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["status"], r["minima"], r["maxima"]) for r in rows] == [("done", "1", "1")] * 3


def test_missing_dask_is_a_helpful_error(monkeypatch, scans):
    import builtins

    real_import = builtins.__import__

    def no_dask(name, *args, **kwargs):
        if name.split(".")[0] in ("distributed", "dask"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(ImportError, match=r"pip install 'eigengrad\[batch\]'"):
        batch.run_batch("gradient", str(scans), progress=False)
