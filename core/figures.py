"""Pictures of results, rendered headless with matplotlib (Agg).

One figure shows the shape's points coloured by a per-point value (the gradient magnitude, or
``kappa`` for a Jacobi set), arrows along the gradient for a subsample of points, critical
points marked by kind and Jacobi points. The camera keeps the data's up axis up on the screen
(``up``: ``"y"`` for OBJ, PLY and OFF files, ``"z"`` for STL and point-cloud formats, see
:func:`default_up`), so a standing figure stands, and looks from a named side (``view``: front,
side, top) or an azimuth/elevation pair. On a point cloud the points hidden behind the near
side are drawn faint, so the near side's colours and arrows read.

The command line, the demo and the examples all draw with :func:`draw_result`.
"""

from __future__ import annotations

import os

import numpy as np

from . import validation
from .fileio import atomic_output
from .pipeline import gradient_segments
from .schema import KIND_HEX, Kind

__all__ = ["render_result", "draw_result", "view_frame", "view_angles", "default_up", "visible_points",
           "VIEWS", "UP_AXES", "MARKERS"]

#: How each kind of critical point is drawn: (marker, colour).
MARKERS = {kind.label: (marker, KIND_HEX[kind])
           for kind, marker in ((Kind.MINIMUM, "v"), (Kind.SADDLE, "X"), (Kind.MAXIMUM, "^"))}
_JACOBI_STYLE = ("o", "black")
#: Named views as (azimuth, elevation) in degrees: azimuth about the up axis from the front
#: (90: the right side), elevation above the horizon.
VIEWS = {"front": (0.0, 0.0), "side": (90.0, 0.0), "top": (0.0, 90.0), "default": (30.0, 20.0)}
#: Up axes a picture can keep up on the screen.
UP_AXES = ("x", "y", "z", "-x", "-y", "-z")
# Conventions of the formats: OBJ, PLY (Stanford scans) and OFF are Y-up; STL and scanner point
# clouds are Z-up, as is Blender.
_FORMAT_UP = {"obj": "y", "ply": "y", "off": "y", "stl": "z", "xyz": "z", "pts": "z", "pcd": "z"}


def default_up(path=None, up: str | None = None) -> str:
    """The up axis of a picture: ``up`` when given, else the convention of the file's format
    (``"y"`` for OBJ, PLY, OFF; ``"z"`` for STL, XYZ, PTS, PCD), else ``"y"``.

    Parameters
    ----------
    path : str or os.PathLike, optional
        The input file, whose extension gives the convention.
    up : str, optional
        An axis of :data:`UP_AXES` (any case) that overrides the convention.

    Returns
    -------
    str
        One of :data:`UP_AXES`.

    Raises
    ------
    ValueError
        When ``up`` is not one of :data:`UP_AXES`.

    Examples
    --------
    >>> default_up("scan.XYZ"), default_up("bunny.ply"), default_up(), default_up("a.stl", up="-Y")
    ('z', 'y', 'y', '-y')
    """
    if up is not None:
        return _check_up(up)
    ext = os.path.splitext(os.fspath(path))[1].lower().lstrip(".") if path is not None else ""
    return _FORMAT_UP.get(ext, "y")


def _check_up(up) -> str:
    text = str(up).lower()
    if text not in UP_AXES:
        raise ValueError(f"up must be one of {UP_AXES}, got {up!r}")
    return text


def view_angles(view=None) -> tuple[float, float]:
    """(azimuth, elevation) in degrees of a view: a name of :data:`VIEWS`, an ``"az,el"``
    string or an (azimuth, elevation) pair; None is the default three-quarter view.

    Parameters
    ----------
    view : str, pair of float or None, optional
        ``"front"``, ``"side"``, ``"top"``, ``"default"``, ``"az,el"`` or ``(az, el)``, in
        degrees.

    Returns
    -------
    azimuth, elevation : float
        Degrees; the azimuth about the up axis from the front, the elevation in [-90, 90].

    Raises
    ------
    ValueError
        For an unknown name, a malformed pair or an elevation outside [-90, 90].

    Examples
    --------
    >>> view_angles("side"), view_angles(" 45, -10 "), view_angles(None) == VIEWS["default"]
    ((90.0, 0.0), (45.0, -10.0), True)
    >>> view_angles((0, 120))
    Traceback (most recent call last):
        ...
    ValueError: view needs a finite azimuth and an elevation in [-90, 90], got (0, 120)
    """
    if view is None:
        return VIEWS["default"]
    if isinstance(view, str):
        name = view.strip().lower()
        if name in VIEWS:
            return VIEWS[name]
        parts = name.split(",")
        try:
            if len(parts) != 2:
                raise ValueError
            view = (float(parts[0]), float(parts[1]))
        except ValueError:
            raise ValueError(f"view must be one of {tuple(VIEWS)} or 'azimuth,elevation' in degrees, "
                             f"got {view!r}") from None
    try:
        azimuth, elevation = (float(v) for v in view)
    except (TypeError, ValueError):
        raise ValueError(f"view must be a name or an (azimuth, elevation) pair, got {view!r}") from None
    if not (np.isfinite(azimuth) and np.isfinite(elevation) and -90.0 <= elevation <= 90.0):
        raise ValueError(f"view needs a finite azimuth and an elevation in [-90, 90], got {view!r}")
    return azimuth, elevation


def _towards_camera(azimuth: float, elevation: float) -> np.ndarray:
    """Unit vector, in the view frame, from the scene towards the camera."""
    e, a = np.radians(elevation), np.radians(azimuth - 90.0)  # matplotlib's azimuth
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _import_pyplot():
    try:
        import matplotlib
    except ImportError:
        raise ImportError("pictures need matplotlib (pip install matplotlib)") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def view_frame(points, up: str = "y") -> tuple[np.ndarray, np.ndarray]:
    """A rotation that puts the data's ``up`` axis on the view frame's z (screen-up), and the
    centre of the points' bounding box.

    The frame is (right, away from the front camera, up): for Y-up data x stays right and the
    front camera looks along -z; for Z-up data x stays right and it looks along +y (Blender's
    front view).

    Parameters
    ----------
    points : (n, 3) array_like
        Positions (any units).
    up : str, optional
        The data's up axis, one of :data:`UP_AXES`.

    Returns
    -------
    rotation : (3, 3) ndarray
        A proper rotation; ``(points - centre) @ rotation`` is in the view frame.
    centre : (3,) ndarray
        The centre of the bounding box, in the units of ``points``.

    Examples
    --------
    >>> import numpy as np
    >>> rotation, centre = view_frame(np.eye(3), up="y")
    >>> rotation.T @ [0.0, 1.0, 0.0]
    array([0., 0., 1.])
    >>> centre.tolist()
    [0.5, 0.5, 0.5]
    """
    p = validation.check_points(points, min_points=1)
    text = _check_up(up)
    axis = "xyz".index(text[-1])
    upward = np.zeros(3)
    upward[axis] = -1.0 if text.startswith("-") else 1.0
    right = np.zeros(3)
    right[1 if axis == 0 else 0] = 1.0
    away = np.cross(upward, right)
    rotation = np.column_stack([right, away, upward])
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    return rotation, centre


def render_result(path, points, values=None, gradient=None, critical=None, jacobi=None, faces=None,
                  value_label: str = "gradient magnitude", title: str | None = None,
                  n_arrows: int = 200, size_px: tuple[int, int] = (1000, 800),
                  signed: bool = False, view=None, up: str = "y") -> None:
    """Write a PNG of a result, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination ``.png``.
    points : (n, 3) array_like
        Positions (any units).
    values : (n,) array_like, optional
        Per-point values for the colours; default the gradient magnitude, else none.
    gradient : (n, 3) array_like, optional
        Vectors, drawn as arrows at ``n_arrows`` points chosen at random (fixed seed) among
        those the camera sees.
    critical : object, optional
        Anything with ``positions`` (c, 3) and ``kinds`` (c,) (e.g. ``CriticalPoints``).
    jacobi : (j, 3) array_like, optional
        Positions of Jacobi points.
    faces : (m, 3) array_like of int, optional
        Triangles: the surface is drawn shaded instead of the points.
    value_label : str, optional
        Colour-bar label.
    title : str, optional
        Title above the picture.
    n_arrows : int, optional
        How many gradient arrows to draw at most.
    size_px : (int, int), optional
        Width and height of the picture in pixels.
    signed : bool, optional
        Colour ``values`` with a diverging map centred on zero.
    view : str or pair of float, optional
        ``"front"``, ``"side"``, ``"top"``, ``"az,el"`` or an (azimuth, elevation) pair in
        degrees (see :func:`view_angles`); default a three-quarter view from the front.
    up : str, optional
        The data's up axis (``"x"``, ``"y"``, ``"z"``, or negated), kept up on the screen.

    Returns
    -------
    None

    Examples
    --------
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(500, "uniform", seed=0)
    >>> render_result("sphere.png", p, values=p[:, 2], view="front", up="z")  # doctest: +SKIP
    """
    path = os.fspath(path)
    if os.path.splitext(path)[1].lower() != ".png":
        raise ValueError(f"picture must be a .png file, got {path!r}")
    view_angles(view)
    _check_up(up)
    p = validation.check_points(points, min_points=1)
    if gradient is not None and np.shape(gradient) != (p.shape[0], 3):
        raise ValueError(f"gradient must have shape ({p.shape[0]}, 3), got {np.shape(gradient)}")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"cannot write {path!r}: folder {folder!r} does not exist")
    plt = _import_pyplot()
    dpi = 100
    fig = plt.figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    try:
        ax = fig.add_subplot(projection="3d")
        draw_result(ax, p, values=values, gradient=gradient, critical=critical, jacobi=jacobi,
                    faces=faces, value_label=value_label, title=title, n_arrows=n_arrows,
                    signed=signed, view=view, up=up)
        with atomic_output(path) as tmp:
            fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)


def draw_result(ax, points, values=None, gradient=None, critical=None, jacobi=None, faces=None,
                value_label: str = "gradient magnitude", title: str | None = None,
                n_arrows: int = 200, signed: bool = False, view=None, up: str = "y",
                colorbar: bool = True):
    """Draw a result on a matplotlib 3D axes (``projection="3d"``).

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D
        The axes to draw on.
    points, values, gradient, critical, jacobi, faces, value_label, title, n_arrows, signed, view, up
        As in :func:`render_result`.
    colorbar : bool, optional
        Add a colour bar for ``values`` to the axes' figure.

    Returns
    -------
    callable
        The function that maps (k, 3) data positions into the axes' frame.

    Examples
    --------
    Drawing needs matplotlib and takes longer than a doctest should; the figure tests draw.

    >>> import matplotlib.pyplot as plt                                     # doctest: +SKIP
    >>> ax = plt.figure().add_subplot(projection="3d")                      # doctest: +SKIP
    >>> from eigengrad import shapes                                        # doctest: +SKIP
    >>> points = shapes.sample_sphere(500, "uniform", seed=0)               # doctest: +SKIP
    >>> to_view = draw_result(ax, points, values=points[:, 2], view="side", up="z")  # doctest: +SKIP
    >>> to_view(points).shape                                               # doctest: +SKIP
    (500, 3)
    """
    p = validation.check_points(points, min_points=1)
    n = p.shape[0]
    if gradient is not None:
        gradient = np.asarray(gradient, dtype=np.float64)
        if gradient.shape != (n, 3):
            raise ValueError(f"gradient must have shape ({n}, 3), got {gradient.shape}")
    if values is None and gradient is not None:
        values = np.linalg.norm(gradient, axis=1)
    if values is not None:
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (n,):
            raise ValueError(f"values must have shape ({n},), got {values.shape}")
    if faces is not None:
        faces = validation.check_faces(faces, n)
    azimuth, elevation = view_angles(view)
    rotation, centre = view_frame(p, up)

    def to_view(x):
        return (np.asarray(x, dtype=np.float64).reshape(-1, 3) - centre) @ rotation

    plt = _import_pyplot()
    fig = ax.figure
    q = to_view(p)
    towards = _towards_camera(azimuth, elevation)
    seen = visible_points(q, towards)
    # Markers and arrows are drawn over the surface, in the order given.
    ax.computed_zorder = False
    colours, norm, cmap = _colour_scale(values, signed, plt)
    if faces is not None:
        _draw_surface(ax, q, faces, colours, towards)
    else:
        _draw_cloud(ax, q, colours, seen, towards)
    if values is not None and colorbar:
        import matplotlib.cm

        mappable = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
        mappable.set_array(values)
        fig.colorbar(mappable, ax=ax, shrink=0.6, pad=0.02, label=value_label,
                     extend=_extend(values, norm, signed))
    if gradient is not None and n_arrows > 0:
        _draw_arrows(ax, p, gradient, n_arrows, to_view, front=seen)
    if critical is not None and len(critical.positions):
        kinds = np.asarray(critical.kinds)
        c = to_view(critical.positions)
        for kind, (marker, colour) in MARKERS.items():
            chosen = kinds == kind
            if chosen.any():
                ax.scatter(c[chosen, 0], c[chosen, 1], c[chosen, 2], marker=marker, color=colour,
                           s=70, edgecolors="white", linewidths=0.6, depthshade=False,
                           label=f"{kind} ({int(chosen.sum())})")
    if jacobi is not None and len(jacobi):
        j = to_view(jacobi)
        marker, colour = _JACOBI_STYLE
        ax.scatter(j[:, 0], j[:, 1], j[:, 2], marker=marker, color=colour, s=6, depthshade=False,
                   label=f"Jacobi set ({j.shape[0]} points)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize=9)
    extent = np.ptp(q, axis=0)
    ax.set_box_aspect(np.maximum(extent, 1e-3 * extent.max()))
    low, high = q.min(axis=0), q.max(axis=0)
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_zlim(low[2], high[2])
    ax.view_init(elev=elevation, azim=azimuth - 90.0)
    ax.set_axis_off()
    if title:
        ax.set_title(title)
    return to_view


def visible_points(q: np.ndarray, towards: np.ndarray, cells: int | None = None) -> np.ndarray:
    """(n,) bool: the points not hidden behind others as the camera sees them (orthographic),
    by a coarse depth buffer of several points of the near side per cell.

    Parameters
    ----------
    q : (n, 3) ndarray
        Positions in the view frame.
    towards : (3,) ndarray
        Unit vector towards the camera.
    cells : int, optional
        Cells across the buffer (default from n, 16 to 256).

    Returns
    -------
    (n,) ndarray of bool
        True where a point is seen.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(2000, "uniform", seed=0)
    >>> seen = visible_points(p, np.array([0.0, 0.0, 1.0]))
    >>> bool(seen[p[:, 2] > 0.3].all()), bool(seen[p[:, 2] < -0.5].any())
    (True, False)
    """
    n = q.shape[0]
    if cells is None:
        cells = int(np.clip(np.sqrt(n / 8.0), 16, 256))
    depth = q @ towards
    # Two screen axes perpendicular to the viewing direction.
    u = np.cross(towards, [0.0, 0.0, 1.0])
    u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-9 else np.array([1.0, 0.0, 0.0])
    v = np.cross(towards, u)
    screen = np.column_stack([q @ u, q @ v])
    low, size = screen.min(axis=0), np.ptp(screen, axis=0).max()
    if size <= 0:
        return np.ones(n, dtype=bool)
    cell = np.minimum(((screen - low) / size * cells).astype(np.int64), cells - 1)
    key = cell[:, 0] * cells + cell[:, 1]
    nearest = np.full(cells * cells, -np.inf)
    np.maximum.at(nearest, key, depth)
    # Seen: within a cell's width of the nearest depth in its cell, plus how much the nearest
    # depth changes to the next cells, since a surface seen at a slant spans that much depth
    # within one cell.
    # Per axis the smaller of the two sides' steps, so that one cell that only far points
    # reach (a gap in the near side) does not widen its neighbours' tolerance.
    grid = nearest.reshape(cells, cells)
    slant = np.zeros_like(grid)
    for axis in (0, 1):
        with np.errstate(invalid="ignore"):  # empty cells: -inf - -inf
            step = np.abs(np.diff(grid, axis=axis))
        step[~np.isfinite(step)] = np.inf
        pad = [(0, 0), (0, 0)]
        pad[axis] = (1, 0)
        before = np.pad(step, pad, constant_values=np.inf)
        pad[axis] = (0, 1)
        after = np.pad(step, pad, constant_values=np.inf)
        side = np.minimum(before, after)
        slant = np.maximum(slant, np.where(np.isfinite(side), side, 0.0))
    tolerance = 1.5 * size / cells + slant.ravel()
    return depth >= nearest[key] - tolerance[key]


def _draw_cloud(ax, q, colours, seen, towards) -> None:
    """Hidden points faint and small, behind; seen points far to near, so near ones cover."""
    n = q.shape[0]
    # Marker area (points^2) shared out of the axes' area, so that subplots are not crowded.
    box = ax.get_position()
    area = float(np.prod(ax.figure.get_size_inches())) * box.width * box.height * 72.0 ** 2
    point_size = float(np.clip(0.2 * area / n, 0.5, 30.0))
    hidden = ~seen
    if hidden.any():
        ax.scatter(q[hidden, 0], q[hidden, 1], q[hidden, 2], color="0.82", alpha=0.25,
                   s=0.5 * point_size, linewidths=0, depthshade=False)
    order = np.flatnonzero(seen)[np.argsort(q[seen] @ towards)]
    shown = colours[order] if colours is not None else "0.55"
    ax.scatter(q[order, 0], q[order, 1], q[order, 2], color=shown, s=point_size, linewidths=0,
               depthshade=False)


def _colour_scale(values, signed, plt):
    """Per-point colours; the range leaves out the top 1% so that a few outliers do not wash
    out the picture (the colour bar marks the clipped end)."""
    import matplotlib.colors

    if values is None:
        return None, None, None
    if signed:
        bound = float(np.percentile(np.abs(values), 99)) or float(np.abs(values).max()) or 1.0
        norm = matplotlib.colors.Normalize(-bound, bound, clip=True)
        cmap = plt.get_cmap("coolwarm")
    else:
        low, high = float(values.min()), float(np.percentile(values, 99))
        if high <= low:
            high = low + 1.0
        norm = matplotlib.colors.Normalize(low, high, clip=True)
        cmap = plt.get_cmap("viridis")
    return cmap(norm(values)), norm, cmap


def _extend(values, norm, signed) -> str:
    over = values.max() > norm.vmax
    under = signed and values.min() < norm.vmin
    return "both" if over and under else "max" if over else "min" if under else "neither"


def _draw_surface(ax, q, faces, colours, towards) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    triangles = q[faces]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = normals / np.where(length > 0, length, 1.0)
    # Two-sided Lambert shading from a light above the camera: shows the shape's relief.
    light = towards + np.array([0.0, 0.0, 0.6])
    shade = 0.45 + 0.55 * np.abs(normals @ (light / np.linalg.norm(light)))
    if colours is None:
        base = np.full((faces.shape[0], 4), [0.75, 0.75, 0.75, 1.0])
    else:
        base = colours[faces].mean(axis=1)
    base[:, :3] *= shade[:, None]
    ax.add_collection3d(Poly3DCollection(triangles, facecolors=base, edgecolors="none", linewidths=0))


def _draw_arrows(ax, points, gradient, n_arrows, to_view, front) -> None:
    candidates = np.flatnonzero(front)
    # A fixed-seed random subsample: file order is often spatial (scan lines), a stride is not.
    chosen = candidates if candidates.size <= n_arrows else np.sort(
        np.random.default_rng(0).choice(candidates, size=n_arrows, replace=False))
    starts, ends, _ = gradient_segments(points, gradient)
    # Segments are sized for every point; spread over the subsample, they may be longer.
    stretch = np.sqrt(0.5 * points.shape[0] / max(chosen.size, 1))
    s = to_view(starts[chosen])
    d = (to_view(ends[chosen]) - s) * stretch
    # Size arrows by the 95th percentile, not by a single peak, and cap the few longer ones.
    length = np.linalg.norm(d, axis=1)
    longest, typical = length.max(initial=0.0), np.percentile(length, 95) if length.size else 0.0
    if typical > 0:
        d *= np.minimum(longest / typical, longest / np.maximum(length, 1e-300))[:, None]
    ax.quiver(s[:, 0], s[:, 1], s[:, 2], d[:, 0], d[:, 1], d[:, 2], color="black", linewidth=0.6,
              arrow_length_ratio=0.3)
