"""The three operators. Each reads the active object into arrays, calls eigengrad, and only
when every result is ready writes the attributes and helper objects; on bad input it reports an
error and leaves the object as it was."""

from __future__ import annotations

import time

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from . import convert, properties

# One small cache of spectral bases per object; the cache keys on positions, faces, N and the
# operator, so edited geometry simply misses.
_basis_caches: dict = {}
CACHE_ENTRIES_PER_OBJECT = 3


def basis_cache(obj):
    """The eigengrad.pipeline.BasisCache of an object (made on first use)."""
    from eigengrad import pipeline

    key = getattr(obj, "session_uid", None) or obj.name_full
    cache = _basis_caches.get(key)
    if cache is None:
        cache = _basis_caches[key] = pipeline.BasisCache(max_entries=CACHE_ENTRIES_PER_OBJECT)
    return cache


def clear_caches() -> None:
    _basis_caches.clear()


class _WindowProgress:
    """eigengrad's progress callback shown on the window manager's progress indicator."""

    def __init__(self, window_manager):
        self.wm = window_manager
        self.stages: list[str] = []

    def __call__(self, stage: str, done: int, total: int) -> None:
        if stage not in self.stages:
            self.stages.append(stage)
        self.wm.progress_update(int(100 * done / max(total, 1)))


_SKIP = {"options": {"SKIP_SAVE"}}


def _count(value: int):
    return None if value == 0 else int(value)


class _EigengradOperator:
    bl_options = {"REGISTER", "UNDO"}

    source: StringProperty(name="Function", default="POSITION_X", **_SKIP,
                           description="A float POINT attribute, a vertex group, or POSITION_X / "
                                       "POSITION_Y / POSITION_Z")
    n_eigs: properties.n_eigs_property(**_SKIP)
    n_function: properties.n_function_property(**_SKIP)
    n_embed: properties.n_embed_property(**_SKIP)
    k: properties.k_property(**_SKIP)
    laplacian: properties.laplacian_property(**_SKIP)
    use_deformed: properties.use_deformed_property(**_SKIP)
    reuse_rest_basis: properties.reuse_rest_basis_property(**_SKIP)

    #: Properties taken from the object's source pickers when not given.
    _object_settings = ("source",)

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type in convert.SUPPORTED_TYPES

    def _fill_from_settings(self, context) -> None:
        """Properties not given (from the panel, the search menu, or a script that names only
        some) take the panel's settings: the scene's scale controls, the object's sources."""
        scene_settings = context.scene.eigengrad
        for name in ("n_eigs", "n_function", "n_embed", "k", "laplacian", "use_deformed",
                     "reuse_rest_basis", "as_curves", "length_scale"):
            if hasattr(self.properties, name) and not self.properties.is_property_set(name):
                setattr(self, name, getattr(scene_settings, name))
        obj = context.active_object
        if obj is not None and obj.type in convert.SUPPORTED_TYPES:
            for name in self._object_settings:
                if not self.properties.is_property_set(name):
                    setattr(self, name, getattr(obj.eigengrad, name))

    # -- shared steps --------------------------------------------------------------------
    def _basis(self, obj, geometry, progress):
        """The spectral basis (cached) and the pose at which to evaluate, or None."""
        cache = basis_cache(obj)
        hits = cache.hits
        if geometry.pose is not None and not self.reuse_rest_basis:
            positions, pose = geometry.pose, None
        else:
            positions, pose = geometry.rest, geometry.pose
        basis = cache.get(positions, geometry.faces, self.n_eigs, self.laplacian.lower(),
                          progress=progress)
        self._cached = cache.hits > hits
        return basis, pose

    def execute(self, context):
        from eigengrad.progress import Progress

        self._fill_from_settings(context)
        obj = context.active_object
        wm = context.window_manager
        window_progress = _WindowProgress(wm)
        progress = Progress(window_progress)
        started = time.perf_counter()
        wm.progress_begin(0, 100)
        try:
            convert.check_object(obj)
            geometry = convert.read_geometry(obj, context.evaluated_depsgraph_get(), self.use_deformed)
            result = self.compute(obj, geometry, progress)
        except ValueError as exc:
            self.report({"ERROR"}, f"{self.bl_label}: {exc}")
            return {"CANCELLED"}
        finally:
            progress.close()
            wm.progress_end()
        with convert.all_or_nothing(obj):
            summary = self.write(context, obj, geometry, result)
        seconds = time.perf_counter() - started
        settings = obj.eigengrad
        settings.last_operation = self.bl_label
        settings.last_seconds = seconds
        settings.last_summary = summary
        settings.last_basis = "cached" if self._cached else "computed"
        self.report({"INFO"}, f"{self.bl_label}: {summary} in {seconds:.2f} s "
                              f"(basis {settings.last_basis})")
        return {"FINISHED"}

    def compute(self, obj, geometry, progress):
        raise NotImplementedError

    def write(self, context, obj, geometry, result) -> str:
        raise NotImplementedError


class EIGENGRAD_OT_gradient(_EigengradOperator, bpy.types.Operator):
    """Eigen-gradient of a function at every point (attributes eigengrad_gradient and
    eigengrad_magnitude), optionally drawn as a Curves object"""

    bl_idname = "eigengrad.gradient"
    bl_label = "Eigen-Gradient"

    as_curves: BoolProperty(name="Draw as Curves", default=True, **_SKIP,
                            description="Also make a Curves object <object>_gradient with one "
                                        "segment per point along the gradient")
    length_scale: FloatProperty(name="Segment Length", default=0.0, min=0.0, subtype="DISTANCE", **_SKIP,
                                description="Length of the longest segment "
                                            "(0: 1.5 times the mean point spacing)")

    def compute(self, obj, geometry, progress):
        import eigengrad
        from eigengrad import pipeline

        f = convert.read_source(obj, geometry.shown, self.source)
        basis, pose = self._basis(obj, geometry, progress)
        grad = eigengrad.eigen_gradient(basis, f, n_function=_count(self.n_function),
                                        n_embed=_count(self.n_embed), k=self.k, points=pose)
        scale = self.length_scale if self.length_scale > 0 else None
        starts, ends, magnitude = pipeline.gradient_segments(geometry.shown, grad, scale)
        return grad, magnitude, starts, ends, basis.d0

    def write(self, context, obj, geometry, result) -> str:
        import numpy as np

        grad, magnitude, starts, ends, spacing = result
        convert.write_point_attribute(obj, convert.GRADIENT_ATTRIBUTE, "FLOAT_VECTOR", grad)
        convert.write_point_attribute(obj, convert.MAGNITUDE_ATTRIBUTE, "FLOAT", magnitude)
        if self.as_curves:
            segments = list(np.stack([starts, ends], axis=1))
            convert.make_curves(f"{obj.name}_gradient", obj, segments, radius=0.06 * spacing,
                                material_name="eigengrad_gradient", colour=(0.05, 0.05, 0.05, 1.0),
                                point_values={convert.MAGNITUDE_ATTRIBUTE: np.repeat(magnitude, 2)})
        return f"gradient of {self.source} at {grad.shape[0]} points"


class EIGENGRAD_OT_critical_points(_EigengradOperator, bpy.types.Operator):
    """Minima, saddles and maxima of a function (attribute eigengrad_critical: 0 none,
    1 minimum, 2 saddle, 3 maximum) and an object of markers coloured by kind"""

    bl_idname = "eigengrad.critical_points"
    bl_label = "Critical Points"

    marker_size: FloatProperty(name="Marker Size", default=0.0, min=0.0, subtype="DISTANCE",
                               description="Size of the markers (0: the mean point spacing)")
    rule: EnumProperty(name="Rule", default="INDEX", items=(
        ("INDEX", "Index", "Piecewise-linear index on each point's fan of neighbours, merged per "
                           "neighbourhood: keeps the Euler characteristic"),
        ("MAGNITUDE", "Magnitude", "The paper's rule read literally: smallest gradient among the "
                                   "neighbours, near zero")))

    def compute(self, obj, geometry, progress):
        from eigengrad import critical_points

        f = convert.read_source(obj, geometry.shown, self.source)
        basis, pose = self._basis(obj, geometry, progress)
        found = critical_points(basis, f, n_function=_count(self.n_function), k=self.k, points=pose,
                                rule=self.rule.lower())
        return found, basis.d0

    def write(self, context, obj, geometry, result) -> str:
        found, spacing = result
        convert.write_point_attribute(obj, convert.CRITICAL_ATTRIBUTE, "INT", found.labels)
        size = self.marker_size if self.marker_size > 0 else spacing
        convert.make_markers(f"{obj.name}_critical", obj, geometry.shown[found.indices],
                             found.kinds, size)
        kinds = [str(k) for k in found.kinds]
        counts = {kind: kinds.count(kind) for kind in ("minimum", "saddle", "maximum")}
        return (f"{counts['minimum']} minima, {counts['saddle']} saddles, "
                f"{counts['maximum']} maxima of {self.source}")


class EIGENGRAD_OT_jacobi_set(_EigengradOperator, bpy.types.Operator):
    """Jacobi set of two functions (attribute eigengrad_jacobi) and a Curves object through it"""

    bl_idname = "eigengrad.jacobi_set"
    bl_label = "Jacobi Set"

    second_source: StringProperty(name="Second Function", default="POSITION_Y", **_SKIP,
                                  description="The second function: a float POINT attribute, a "
                                              "vertex group, or POSITION_X / _Y / _Z")
    _object_settings = ("source", "second_source")

    def compute(self, obj, geometry, progress):
        from eigengrad import jacobi_set

        f = convert.read_source(obj, geometry.shown, self.source)
        g = convert.read_source(obj, geometry.shown, self.second_source)
        basis, pose = self._basis(obj, geometry, progress)
        found = jacobi_set(basis, f, g, n_function=_count(self.n_function), k=self.k, points=pose,
                           normals=geometry.normals)
        return found, basis.d0

    def write(self, context, obj, geometry, result) -> str:
        found, spacing = result
        convert.write_point_attribute(obj, convert.JACOBI_ATTRIBUTE, "BOOLEAN", found.mask)
        polylines = [geometry.shown[line] for line in found.polylines if len(line)]
        convert.make_curves(f"{obj.name}_jacobi", obj, polylines, radius=0.15 * spacing,
                            material_name="eigengrad_jacobi", colour=(1.0, 0.75, 0.05, 1.0))
        return (f"Jacobi set of {self.source} and {self.second_source}: "
                f"{len(found.indices)} points on {len(polylines)} curves")


classes = (EIGENGRAD_OT_gradient, EIGENGRAD_OT_critical_points, EIGENGRAD_OT_jacobi_set)
