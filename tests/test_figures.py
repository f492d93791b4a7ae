"""Pictures: the data's up axis is up on the screen in every view, the named views look from
where they say, a file's format gives the default up axis, hidden points are the far ones, and
the progress bars show the time left. What can be checked without looking at pixels."""

import io
import os

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import matplotlib  # noqa: E402

matplotlib.use("Agg", force=True)
import matplotlib.pyplot as plt  # noqa: E402
from mpl_toolkits.mplot3d import proj3d  # noqa: E402

from eigengrad import figures, shapes  # noqa: E402
from eigengrad.progress import Progress, tqdm_progress  # noqa: E402

SAMPLES = os.path.join(os.path.dirname(pytest.importorskip("pymeshlab").__file__), "tests", "sample_meshes")


def _screen(ax, to_view, x):
    """Screen coordinates (display pixels) of data positions x (k, 3) as matplotlib draws them."""
    q = to_view(x)
    sx, sy, _ = proj3d.proj_transform(q[:, 0], q[:, 1], q[:, 2], ax.get_proj())
    return ax.transData.transform(np.column_stack([sx, sy]))


def _drawn(points, **kwargs):
    fig = plt.figure(figsize=(4, 4))
    ax = fig.add_subplot(projection="3d")
    to_view = figures.draw_result(ax, points, values=points[:, 0], **kwargs)
    fig.canvas.draw()
    return fig, ax, to_view


@pytest.mark.parametrize("up", ["x", "y", "z", "-y"])
@pytest.mark.parametrize("view", ["front", "side", "default", "30,45", (200.0, -20.0)])
def test_the_up_axis_is_screen_up(up, view):
    points = shapes.sample_sphere(300, "uniform", seed=0)
    fig, ax, to_view = _drawn(points, up=up, view=view)
    try:
        axis = np.zeros(3)
        axis["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
        bottom, top = _screen(ax, to_view, np.array([-0.5 * axis, 0.5 * axis]))
        assert top[1] > bottom[1] + 1.0  # higher on the screen
        # Straight up (matplotlib draws in perspective: a line off the centre leans a hair).
        assert abs(top[0] - bottom[0]) < 1e-3 * abs(top[1] - bottom[1])
    finally:
        plt.close(fig)


def test_named_views_look_from_their_side():
    """Z-up data (Blender's front view looks along +y): in front, x runs to the right; from the
    side (the right), y runs to the right; from the top, x to the right and y up the screen."""
    points = shapes.sample_sphere(300, "uniform", seed=0)
    ex, ey = np.array([[0.5, 0, 0], [0, 0, 0]]), np.array([[0, 0.5, 0], [0, 0, 0]])
    for view, right, upward in (("front", ex, None), ("side", ey, None), ("top", ex, ey)):
        fig, ax, to_view = _drawn(points, up="z", view=view)
        try:
            end, origin = _screen(ax, to_view, right)
            assert end[0] > origin[0] + 1.0, view
            if upward is not None:
                end, origin = _screen(ax, to_view, upward)
                assert end[1] > origin[1] + 1.0, view
        finally:
            plt.close(fig)
    # The front of Y-up data looks along -z: x to the right.
    fig, ax, to_view = _drawn(points, up="y", view="front")
    try:
        end, origin = _screen(ax, to_view, ex)
        assert end[0] > origin[0] + 1.0
        towards = figures._towards_camera(*figures.view_angles("front"))
        rotation, _ = figures.view_frame(points, "y")
        np.testing.assert_allclose(rotation @ towards, [0, 0, 1], atol=1e-12)  # the camera is at +z
    finally:
        plt.close(fig)


def test_default_up_follows_the_file_format_and_stands_the_samples_up():
    assert figures.default_up("scan.obj") == figures.default_up("bunny.PLY") == "y"
    assert figures.default_up("part.stl") == figures.default_up("lidar.pcd") == "z"
    assert figures.default_up("bunny.ply", up="-z") == "-z"
    with pytest.raises(ValueError, match="up must be one of"):
        figures.default_up("bunny.ply", up="w")
    from eigengrad import meshio

    # PyMeshLab's bunny and cow stand on y: their height is y, and the bunny's ears (the top of
    # the figure) are at its largest y.
    for name in ("bunny10k_textured.obj", "cow.obj", "airplane.obj"):
        points = meshio.read_geometry(os.path.join(SAMPLES, name)).points
        rotation, centre = figures.view_frame(points, figures.default_up(name))
        q = (points - centre) @ rotation
        np.testing.assert_allclose(q[:, 2], points[:, 1] - centre[1])


def test_views_are_checked():
    assert figures.view_angles("front") == (0.0, 0.0)
    assert figures.view_angles(" Top ") == (0.0, 90.0)
    assert figures.view_angles("45,-10") == (45.0, -10.0)
    for bad in ("behind", "1,2,3", "a,b", (0.0, 100.0), (np.nan, 0.0)):
        with pytest.raises(ValueError, match="view"):
            figures.view_angles(bad)


@pytest.mark.parametrize("n, sampling", [(4000, "uniform"), (30000, "polar")])
def test_hidden_points_are_the_far_ones(n, sampling):
    points = shapes.sample_sphere(n, sampling, seed=1)
    for view in ("front", "top", "30,20"):
        towards = figures._towards_camera(*figures.view_angles(view))
        q = points @ figures.view_frame(points, "z")[0]
        seen = figures.visible_points(q, towards)
        depth = q @ towards
        # On a unit sphere the near hemisphere is seen and the far one hidden, but for a band
        # about the silhouette and a few points where the coarse buffer errs.
        assert np.mean((depth > 0.25) & ~seen) < 0.005, view
        assert np.mean((depth < -0.25) & seen) < 0.005, view
        assert np.median(depth[seen]) > 0.3 and np.median(depth[~seen]) < -0.3, view


def test_the_picture_is_written_and_checks_its_inputs(tmp_path):
    points = shapes.sample_sphere(500, "uniform", seed=0)
    path = tmp_path / "cloud.png"
    figures.render_result(path, points, gradient=np.cross(points, [0, 0, 1.0]), view="side", up="z")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="view must be"):
        figures.render_result(tmp_path / "x.png", points, view="behind")
    with pytest.raises(ValueError, match="up must be"):
        figures.render_result(tmp_path / "x.png", points, up="upward")
    assert sorted(os.listdir(tmp_path)) == ["cloud.png"]


def test_progress_bars_show_the_time_left():
    stream = io.StringIO()
    callback = tqdm_progress()
    assert callback is not None
    from tqdm import tqdm

    original = tqdm.__init__

    def to_stream(self, *args, **kwargs):
        kwargs["file"] = stream
        original(self, *args, **kwargs)

    tqdm.__init__ = to_stream
    try:
        progress = Progress(callback)
        progress.start("eigensolve", total=100)
        progress.update(40)
        progress.close()
    finally:
        tqdm.__init__ = original
    text = stream.getvalue()
    assert "eigensolve" in text and "<" in text  # elapsed<remaining
    # The estimate itself: the mean rate so far.
    progress = Progress()
    progress.start("stage", total=10)
    assert progress.remaining() is None
    progress._t0 -= 4.0  # four seconds ago
    progress.update(2)
    assert progress.remaining() == pytest.approx(16.0, rel=0.05)
