"""Pictures of results, rendered headless with matplotlib (Agg).

One figure shows the shape's points coloured by a per-point value (the gradient magnitude, or
``kappa`` for a Jacobi set), arrows along the gradient for a subsample of points, critical
points marked by kind and Jacobi points. The view looks along the shape's thinnest principal
direction, so the broadest side faces the camera whatever the file's axes are.
"""

from __future__ import annotations

import os

import numpy as np

from . import validation
from .fileio import atomic_output
from .pipeline import gradient_segments
from .schema import KIND_HEX, Kind

__all__ = ["render_result", "view_frame", "MARKERS"]

#: How each kind of critical point is drawn: (marker, colour).
MARKERS = {kind.label: (marker, KIND_HEX[kind])
           for kind, marker in ((Kind.MINIMUM, "v"), (Kind.SADDLE, "X"), (Kind.MAXIMUM, "^"))}
_JACOBI_STYLE = ("o", "black")
#: Camera angles (degrees) in the frame of :func:`view_frame`.
ELEVATION, AZIMUTH = 35.0, -60.0


def _towards_camera() -> np.ndarray:
    """Unit vector from the scene towards matplotlib's camera at ELEVATION, AZIMUTH."""
    e, a = np.radians(ELEVATION), np.radians(AZIMUTH)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _import_pyplot():
    try:
        import matplotlib
    except ImportError:
        raise ImportError("pictures need matplotlib (pip install matplotlib)") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def view_frame(points) -> tuple[np.ndarray, np.ndarray]:
    """A right-handed orthonormal frame whose columns are the principal directions of the
    points, broadest first, and their centroid.

    Returns
    -------
    rotation : (3, 3); ``(points - centre) @ rotation`` puts the thinnest direction on z.
    centre : (3,)
    """
    p = validation.check_points(points, min_points=1)
    centre = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - centre, full_matrices=False)
    rotation = vt.T.copy()
    if np.linalg.det(rotation) < 0:
        rotation[:, 2] *= -1.0
    return rotation, centre


def render_result(path, points, values=None, gradient=None, critical=None, jacobi=None, faces=None,
                  value_label: str = "gradient magnitude", title: str | None = None,
                  n_arrows: int = 200, size_px: tuple[int, int] = (1000, 800),
                  signed: bool = False) -> None:
    """Write a PNG of a result, atomically.

    Parameters
    ----------
    path : destination ``.png``.
    points : (n, 3) positions.
    values : (n,) per-point values for the colours; default the gradient magnitude, else none.
    gradient : (n, 3) vectors, drawn as arrows at ``n_arrows`` points chosen at random (fixed
        seed) on the half of the shape nearer the camera.
    critical : an object with ``positions`` (c, 3) and ``kinds`` (c,) (e.g. ``CriticalPoints``).
    jacobi : (j, 3) positions of Jacobi points.
    faces : (m, 3) triangles: the surface is drawn shaded instead of the points.
    value_label : colour-bar label.
    signed : colour ``values`` with a diverging map centred on zero.
    """
    path = os.fspath(path)
    if os.path.splitext(path)[1].lower() != ".png":
        raise ValueError(f"picture must be a .png file, got {path!r}")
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
    rotation, centre = view_frame(p)

    def to_view(x):
        return (np.asarray(x, dtype=np.float64).reshape(-1, 3) - centre) @ rotation

    plt = _import_pyplot()
    dpi = 100
    fig = plt.figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    try:
        ax = fig.add_subplot(projection="3d")
        q = to_view(p)
        # Markers and arrows are drawn over the surface, in the order given.
        ax.computed_zorder = False
        colours, norm, cmap = _colour_scale(values, signed, plt)
        if faces is not None:
            _draw_surface(ax, q, faces, colours)
        else:
            point_size = float(np.clip(12000.0 / n, 0.5, 20.0))
            ax.scatter(q[:, 0], q[:, 1], q[:, 2], color=colours if values is not None else "0.6",
                       s=point_size, linewidths=0)
        if values is not None:
            import matplotlib.cm

            mappable = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
            mappable.set_array(values)
            fig.colorbar(mappable, ax=ax, shrink=0.6, pad=0.02, label=value_label,
                         extend=_extend(values, norm, signed))
        if gradient is not None and n_arrows > 0:
            _draw_arrows(ax, p, gradient, n_arrows, to_view, front=_visible(q))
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
        ax.view_init(elev=ELEVATION, azim=AZIMUTH)
        ax.set_axis_off()
        if title:
            ax.set_title(title)
        with atomic_output(path) as tmp:
            fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)


def _visible(q: np.ndarray, cells: int = 48) -> np.ndarray:
    """(n,) bool: points not hidden behind others, by a coarse depth buffer seen from the camera
    (orthographic), so arrows are drawn where the surface faces the viewer."""
    towards = _towards_camera()
    depth = q @ towards
    # Two screen axes perpendicular to the viewing direction.
    u = np.cross(towards, [0.0, 0.0, 1.0])
    u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-9 else np.array([1.0, 0.0, 0.0])
    v = np.cross(towards, u)
    screen = np.column_stack([q @ u, q @ v])
    low, size = screen.min(axis=0), np.ptp(screen, axis=0).max()
    if size <= 0:
        return np.ones(q.shape[0], dtype=bool)
    cell = np.minimum(((screen - low) / size * cells).astype(np.int64), cells - 1)
    key = cell[:, 0] * cells + cell[:, 1]
    nearest = np.full(cells * cells, -np.inf)
    np.maximum.at(nearest, key, depth)
    tolerance = 0.02 * float(np.ptp(depth)) + 1e-300
    return depth >= nearest[key] - tolerance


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


def _draw_surface(ax, q, faces, colours) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    triangles = q[faces]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = normals / np.where(length > 0, length, 1.0)
    # Two-sided Lambert shading from a light above the camera: shows the shape's relief.
    light = np.array([0.3, -0.5, 0.8])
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
