"""Gradient field and critical points of a function on a point cloud, drawn to a PNG.

Loads a point cloud (a PLY given on the command line, or the Stanford bunny that ships with
PyMeshLab's tests), thins it to a few thousand points, computes the eigen-gradient of a
function (the height by default) and its critical points, optionally saves the cloud with
its gradient attributes to PLY, and renders a picture: with Open3D's offscreen renderer when this machine
has one (tried in a separate process, since a missing GPU driver can hang or crash it),
otherwise with matplotlib.

    python open3d_ext/examples/bunny_critical_points.py --output bunny.png
    python open3d_ext/examples/bunny_critical_points.py scan.ply --function z --n-function 15
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass

import numpy as np

from eigengrad import open3d_ext as eo3d

#: Seconds allowed to the offscreen renderer before the matplotlib picture is drawn instead.
OFFSCREEN_TIMEOUT = 60.0
IMAGE_SIZE = (800, 600)


@dataclass
class ExampleResult:
    """What :func:`run` computed and wrote."""

    cloud: object  # open3d.t.geometry.PointCloud with the gradient attributes
    basis: object
    gradient: np.ndarray  # (n, 3)
    critical: object  # eigengrad CriticalPoints with point_cloud attached
    lineset: object  # open3d.geometry.LineSet
    image_path: str
    renderer: str  # "open3d" or "matplotlib"
    ply_path: str | None


def bunny_path() -> str:
    """The bunny mesh in PyMeshLab's test data."""
    try:
        import pymeshlab
    except ImportError as exc:
        raise ImportError("the bunny comes with PyMeshLab (pip install pymeshlab); "
                          "or pass a PLY file of your own") from exc
    path = os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes", "bunny.obj")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"PyMeshLab's bunny is not at {path}; pass a PLY file of your own")
    return path


def load_cloud(path: str | None = None, n_points: int = 3000):
    """A tensor point cloud of at most ``n_points`` points, thinned by farthest-point sampling.

    ``path`` is a point cloud Open3D reads (its point attributes are kept, so one of them can
    be the function) or an OBJ/OFF/STL mesh, whose vertices are used; None loads PyMeshLab's
    bunny.
    """
    import open3d as o3d

    path = bunny_path() if path is None else path
    if not os.path.isfile(path):
        raise ValueError(f"no such file: {path!r}")
    if path.lower().endswith((".obj", ".off", ".stl")):
        mesh = o3d.io.read_triangle_mesh(path)
        cloud = o3d.t.geometry.PointCloud.from_legacy(o3d.geometry.PointCloud(mesh.vertices), o3d.core.float64)
    else:
        cloud = o3d.t.io.read_point_cloud(path)
    if cloud.is_empty():
        raise ValueError(f"{path!r} holds no points Open3D can read")
    # Thinned with the legacy cloud's fast sampler; the picked rows of the tensor cloud keep
    # every point attribute.
    positions = cloud.point.positions.numpy()
    thinned = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(positions.astype(np.float64)))
    thinned = thinned.remove_duplicated_points()
    if len(thinned.points) > n_points:
        thinned = thinned.farthest_point_down_sample(n_points)
    from scipy.spatial import cKDTree

    rows = np.sort(cKDTree(positions).query(np.asarray(thinned.points))[1])
    return cloud.select_by_index(o3d.core.Tensor(rows.astype(np.int64)))


def run(path: str | None = None, output: str = "bunny_critical_points.png", n_points: int = 3000,
        n_eigs: int = 60, n_function: int = 20, function: str = "y", renderer: str = "auto",
        ply_output: str | None = None) -> ExampleResult:
    """Compute the field and its critical points and draw them.

    Parameters
    ----------
    path : input PLY (or OBJ) file; None uses PyMeshLab's bunny.
    output : PNG to write.
    n_points, n_eigs : size of the thinned cloud and of its spectral basis.
    n_function : eigenvectors kept for the critical points (fewer: a simpler set).
    function : ``"x"``, ``"y"``, ``"z"`` or the name of a point attribute of the PLY.
    renderer : ``"auto"`` (Open3D offscreen if it works, else matplotlib), ``"open3d"`` or
        ``"matplotlib"``.
    ply_output : where to save the cloud with its gradient attributes (None: not saved).
    """
    import open3d as o3d

    if renderer not in ("auto", "open3d", "matplotlib"):
        raise ValueError(f"renderer must be 'auto', 'open3d' or 'matplotlib', got {renderer!r}")
    cloud = load_cloud(path, n_points)
    basis = eo3d.spectral_basis(cloud, n_eigs=n_eigs)
    gradient = eo3d.eigen_gradient(cloud, function, basis=basis)
    critical = eo3d.critical_points(cloud, function, basis=basis, n_function=n_function)
    lineset = eo3d.gradient_lineset(cloud, gradient)
    if ply_output is not None and not o3d.t.io.write_point_cloud(ply_output, cloud):
        raise OSError(f"Open3D could not write {ply_output!r}")
    used = None
    if renderer in ("auto", "open3d"):
        if render_open3d(cloud, critical.point_cloud, lineset, output):
            used = "open3d"
        elif renderer == "open3d":
            raise RuntimeError("Open3D's offscreen renderer does not work on this machine")
    if used is None:
        render_matplotlib(cloud, critical, output)
        used = "matplotlib"
    return ExampleResult(cloud, basis, gradient, critical, lineset, output, used, ply_output)


def _view(points: np.ndarray):
    centre = points.mean(axis=0)
    radius = float(np.linalg.norm(points - centre, axis=1).max())
    return centre, radius


def _magnitude_colored(cloud):
    """A legacy copy of the cloud coloured by gradient magnitude."""
    legacy = cloud.to_legacy()
    magnitude = cloud.point[eo3d.MAGNITUDE_ATTRIBUTE].numpy().reshape(-1)
    import open3d as o3d

    legacy.colors = o3d.utility.Vector3dVector(eo3d.magnitude_colors(magnitude))
    return legacy


def render_open3d(cloud, critical_cloud, lineset, output: str, timeout: float = OFFSCREEN_TIMEOUT) -> bool:
    """Render with Open3D's offscreen renderer in a child process; True if a PNG was written."""
    import open3d as o3d

    with tempfile.TemporaryDirectory() as folder:
        files = [os.path.join(folder, name) for name in ("cloud.ply", "critical.ply", "lines.ply")]
        o3d.io.write_point_cloud(files[0], _magnitude_colored(cloud))
        o3d.io.write_point_cloud(files[1], critical_cloud)
        o3d.io.write_line_set(files[2], lineset)
        partial = os.path.join(folder, "image.png")
        try:
            done = subprocess.run([sys.executable, os.path.abspath(__file__), "--render-open3d", folder, partial],
                                  capture_output=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return False
        if done.returncode != 0 or not os.path.isfile(partial):
            return False
        os.replace(partial, output)
    return True


def _render_open3d_child(folder: str, output: str) -> None:
    """Runs in the child process of :func:`render_open3d`."""
    import open3d as o3d
    from open3d.visualization import rendering

    cloud = o3d.io.read_point_cloud(os.path.join(folder, "cloud.ply"))
    critical = o3d.io.read_point_cloud(os.path.join(folder, "critical.ply"))
    lines = o3d.io.read_line_set(os.path.join(folder, "lines.ply"))
    renderer = rendering.OffscreenRenderer(*IMAGE_SIZE)
    renderer.scene.set_background([1.0, 1.0, 1.0, 1.0])
    for name, geometry, size in (("cloud", cloud, 3.0), ("critical", critical, 14.0), ("lines", lines, 1.0)):
        material = rendering.MaterialRecord()
        material.shader = "unlitLine" if name == "lines" else "defaultUnlit"
        material.point_size = size
        material.line_width = size
        renderer.scene.add_geometry(name, geometry, material)
    centre, radius = _view(np.asarray(cloud.points))
    renderer.setup_camera(40.0, centre, centre + np.array([0.0, 0.0, 3.0 * radius]), [0.0, 1.0, 0.0])
    image = renderer.render_to_image()
    if not o3d.io.write_image(output, image):
        raise OSError(f"could not write {output}")


def render_matplotlib(cloud, critical, output: str) -> None:
    """Draw the cloud coloured by gradient magnitude, gradient arrows and the critical points
    with eigengrad's own matplotlib picture."""
    from eigengrad.figures import render_result

    points = cloud.point.positions.numpy().astype(np.float64)
    render_result(output, points, gradient=eo3d.stored_gradient(cloud), critical=critical,
                  title="eigen-gradient magnitude and critical points", size_px=IMAGE_SIZE)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("path", nargs="?", default=None, help="input PLY (default: PyMeshLab's bunny)")
    parser.add_argument("--output", default="bunny_critical_points.png", help="PNG to write")
    parser.add_argument("--ply-output", default=None, help="save the cloud with its gradient to this PLY")
    parser.add_argument("--points", type=int, default=3000, help="thin the cloud to this many points")
    parser.add_argument("--n-eigs", type=int, default=60)
    parser.add_argument("--n-function", type=int, default=20)
    parser.add_argument("--function", default="y", help="'x', 'y', 'z' or a point attribute name")
    parser.add_argument("--renderer", default="auto", choices=("auto", "open3d", "matplotlib"))
    parser.add_argument("--render-open3d", nargs=2, metavar=("FOLDER", "PNG"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.render_open3d:
        _render_open3d_child(*args.render_open3d)
        return 0
    try:
        result = run(args.path, args.output, args.points, args.n_eigs, args.n_function, args.function,
                     args.renderer, args.ply_output)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    kinds, counts = np.unique(np.asarray(result.critical.kinds), return_counts=True)
    summary = ", ".join(f"{c} {k}" for k, c in zip(kinds, counts)) or "none"
    print(f"{result.cloud.point.positions.shape[0]} points; critical points: {summary} "
          f"({result.critical.scale_summary}); picture ({result.renderer}): {result.image_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
