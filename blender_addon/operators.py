"""The three operators. Each reads the active object into arrays on the main thread, computes
with eigengrad, and only when every result is ready writes the attributes and helper objects;
on bad input, on Esc, or when the object changed meanwhile, it leaves the object as it was.

From the sidebar (``INVOKE_DEFAULT``) the computation runs on a worker thread while a modal
handler, woken by a window-manager timer, shows the stage and its progress in the status bar;
Esc cancels. From a script (``EXEC_DEFAULT``, the default of ``bpy.ops``) and from the redo
panel it runs synchronously in ``execute``. Only the main thread touches Blender data: the
worker gets plain arrays and returns plain arrays (:class:`Solve`).

The spectral basis is kept in memory per object and, with the scene setting *Keep Basis in
File*, stored on the object's data (:func:`convert.store_basis`), so a saved and reopened file
reuses it instead of repeating the eigensolve.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

import eigengrad
from eigengrad import pipeline
from eigengrad.gradient import gradient_and_scale
from eigengrad.progress import ProcessEnded, ProcessRun, Progress

from . import convert, properties

#: Seconds between two wake-ups of the modal handler while the worker computes.
TIMER_SECONDS = 0.1
CACHE_ENTRIES_PER_OBJECT = 3
# Bases kept in memory, per object, keyed by convert.basis_key.
_basis_caches: dict = {}


class ObjectBases:
    """A small LRU of one object's spectral bases in memory, with counters of how each run
    got its basis (``hits`` from memory, ``stored`` from the file, ``misses`` computed)."""

    def __init__(self, max_entries: int = CACHE_ENTRIES_PER_OBJECT):
        self.max_entries = max_entries
        self.entries: OrderedDict = OrderedDict()
        self.hits = self.stored = self.misses = 0

    def get(self, key):
        basis = self.entries.get(key)
        if basis is not None:
            self.entries.move_to_end(key)
        return basis

    def put(self, key, basis) -> None:
        self.entries[key] = basis
        self.entries.move_to_end(key)
        while len(self.entries) > self.max_entries:
            self.entries.popitem(last=False)

    def __len__(self) -> int:
        return len(self.entries)


def basis_cache(obj) -> ObjectBases:
    """The in-memory bases of an object (made on first use)."""
    key = getattr(obj, "session_uid", None) or obj.name_full
    cache = _basis_caches.get(key)
    if cache is None:
        cache = _basis_caches[key] = ObjectBases()
    return cache


def clear_caches() -> None:
    _basis_caches.clear()


@bpy.app.handlers.persistent
def _clear_caches_on_load(*_args) -> None:
    # Another file's objects may reuse session ids; its bases come from the file itself.
    clear_caches()


class _WindowProgress:
    """eigengrad's progress callback shown on the window manager's progress indicator."""

    def __init__(self, window_manager):
        self.wm = window_manager
        self.stages: list[str] = []

    def __call__(self, stage: str, done: int, total: int) -> None:
        if stage not in self.stages:
            self.stages.append(stage)
        self.wm.progress_update(int(100 * done / max(total, 1)))


class Cancelled(Exception):
    """Raised in the worker at its next progress report after Esc."""


def _count(value: int):
    return None if value == 0 else int(value)


class Solve:
    """One run of an operator: read (main thread), compute (any thread, no Blender data),
    write (main thread).

    ``Solve.prepare(operator_class, context, **given)`` reads the active object and the
    options (those not given come from the panel's settings); then either :meth:`run_here`
    (synchronous) or :meth:`start` and :meth:`step` once per timer event until it returns
    ``{"FINISHED"}`` or ``{"CANCELLED"}``; :meth:`finish` writes the results.
    """

    def __init__(self, kind, context, options: dict, report=None):
        self.kind, self.options = kind, options
        self.label = kind.bl_label
        self.report = report if report is not None else (lambda level, message: None)
        obj = context.active_object
        convert.check_object(obj)
        self.object_name, self.object_uid = obj.name, getattr(obj, "session_uid", None)
        self.geometry = convert.read_geometry(obj, context.evaluated_depsgraph_get(), options["use_deformed"])
        self.rest_hash = convert.positions_hash(self.geometry.rest)
        self.functions = [convert.read_source(obj, self.geometry.shown, options[name])
                          for name in kind.sources]
        geometry = self.geometry
        if geometry.pose is not None and not options["reuse_rest_basis"]:
            self.positions, self.pose = geometry.pose, None
        else:
            self.positions, self.pose = geometry.rest, geometry.pose
        self.laplacian = convert.resolve_laplacian(options["laplacian"], geometry.faces)
        self.key = convert.basis_key(self.positions, geometry.faces, options["n_eigs"], self.laplacian)
        cache = basis_cache(obj)
        self.basis, self.origin = cache.get(self.key), "cached"
        if self.basis is None:
            self.basis, self.origin = convert.stored_basis(obj.data, self.key), "stored"
        if self.basis is None:
            self.origin = "computed"
        self.cancelled = False
        self.result = self.error = self.scale = None
        self.thread: threading.Thread | None = None
        #: The eigensolve runs in a child process on the modal path (see start()).
        self.in_process = False
        self.process_run = None
        self.solver_pid: int | None = None
        #: Why the child process could not compute the basis, if it could not.
        self.child_failure: str | None = None
        self.timer = None
        self.window_manager = None
        self.started = time.perf_counter()
        #: Timer events handled, and those handled while the worker was in the eigensolve.
        self.timer_calls = self.calls_during_eigensolve = 0
        #: Every status-bar text shown, in order.
        self.status_history: list[str] = []
        self._inline_progress = None
        self.progress = Progress(self._on_progress)

    @classmethod
    def prepare(cls, kind, context, report=None, **given) -> "Solve":
        return cls(kind, context, kind.gather_options(context, given), report)

    # -- the worker's side (no Blender data) ------------------------------------------------
    def _on_progress(self, stage: str, done: int, total: int) -> None:
        if self.cancelled:
            raise Cancelled()
        if self._inline_progress is not None:
            self._inline_progress(stage, done, total)

    def _work(self) -> None:
        try:
            basis = self.basis
            if basis is None:
                arguments = (self.positions, self.geometry.faces, self.options["n_eigs"], self.laplacian)
                basis = self._basis_in_child(arguments) if self.in_process else None
                if basis is None:
                    basis = pipeline.build_basis(*arguments, progress=self.progress)
            self.progress.start(self.kind.stage, total=1)
            result, self.scale = self.kind.compute(self.options, self.geometry, self.functions, basis, self.pose)
            self.progress.update(1)
            self.progress.close()
            self.result = (basis, result)
        except Exception as exc:  # reported on the main thread
            if self.cancelled or isinstance(exc, Cancelled):
                self.result = None
            else:
                self.error = exc

    def _basis_in_child(self, arguments):
        """The basis from a child process, whose own interpreter a solver holding the
        interpreter lock cannot starve the window from, and which Esc stops at once; None when
        no child process could run it (then the worker thread computes it)."""
        self.process_run = ProcessRun(pipeline.build_basis, arguments, progress=self.progress)
        if self.cancelled:
            raise Cancelled()
        try:
            self.process_run.start()
            self.solver_pid = self.process_run.pid
            return self.process_run.wait()
        except (OSError, ProcessEnded) as exc:
            if self.cancelled:
                raise Cancelled() from None
            self.child_failure = str(exc)
            self.solver_pid = None
            return None

    def run_here(self, window_manager=None) -> None:
        """Compute on this thread (scripts, the redo panel)."""
        if window_manager is not None:
            self._inline_progress = _WindowProgress(window_manager)
            window_manager.progress_begin(0, 100)
        try:
            self._work()
        finally:
            if window_manager is not None:
                window_manager.progress_end()

    # -- the main thread's side ---------------------------------------------------------------
    def start(self, context=None) -> None:
        """Start the worker; with a window, also the timer that wakes the modal handler."""
        self.in_process = True
        self.thread = threading.Thread(target=self._work, name=f"eigengrad {self.label}", daemon=True)
        self.thread.start()
        if context is not None and context.window is not None:
            wm = self.window_manager = context.window_manager
            self.timer = wm.event_timer_add(TIMER_SECONDS, window=context.window)
            wm.progress_begin(0, 100)

    @property
    def running(self) -> bool:
        return self.thread is not None and self.thread.is_alive()

    def status_text(self) -> str:
        stage, done, total = self.progress.stage, self.progress.done, self.progress.total
        elapsed = time.perf_counter() - self.started
        if stage is None:
            return f"{self.label}: starting ({elapsed:.0f} s) - Esc to cancel"
        left = self.progress.remaining()
        eta = f", about {left:.0f} s left in this stage" if left is not None else ""
        # A one-step stage has no percentage to show.
        share = f" {100 * done // max(total, 1)}%" if total > 1 else ""
        return f"{self.label}: {stage}{share} ({elapsed:.0f} s{eta}) - Esc to cancel"

    def step(self, context, event_type: str) -> set:
        """The modal handler's work for one event."""
        if event_type == "ESC":
            self.cancel(context)
            return {"CANCELLED"}
        if event_type != "TIMER":
            return {"PASS_THROUGH"}
        self.timer_calls += 1
        if self.running:
            if self.progress.stage == "eigensolve":
                self.calls_during_eigensolve += 1
            text = self.status_text()
            self.status_history.append(text)
            _show_status(context, text)
            if self.window_manager is not None:
                self.window_manager.progress_update(100 * self.progress.done // max(self.progress.total, 1))
            return {"RUNNING_MODAL"}
        self.end(context)
        return self.finish(context)

    def cancel(self, context) -> None:
        """Esc: the worker stops at its next progress report; nothing is written."""
        self.cancelled = True
        if self.process_run is not None:
            self.process_run.terminate()
        self.end(context)
        self.report({"INFO"}, f"{self.label}: cancelled, nothing changed")

    def end(self, context) -> None:
        if self.timer is not None:
            self.window_manager.event_timer_remove(self.timer)
            self.window_manager.progress_end()
            self.timer = None
        _show_status(context, None)

    def finish(self, context) -> set:
        """Write the results (main thread); ``{"FINISHED"}`` or ``{"CANCELLED"}``."""
        if self.cancelled or (self.result is None and self.error is None):
            return {"CANCELLED"}
        if self.error is not None:
            if not isinstance(self.error, ValueError):
                raise self.error
            self.report({"ERROR"}, f"{self.label}: {self.error}")
            return {"CANCELLED"}
        obj = bpy.data.objects.get(self.object_name)
        if (obj is None or getattr(obj, "session_uid", None) != self.object_uid
                or obj.type not in convert.SUPPORTED_TYPES
                or convert.positions_hash(convert.read_geometry(obj).rest) != self.rest_hash):
            self.report({"ERROR"}, f"{self.label}: {self.object_name!r} was changed or removed while "
                                   f"eigengrad computed; nothing was written, run it again")
            return {"CANCELLED"}
        basis, result = self.result
        scene_settings = context.scene.eigengrad
        with convert.all_or_nothing(obj):
            summary = self.kind.write(context, obj, self.geometry, result, self.options)
            if self.origin == "computed" and scene_settings.keep_basis_in_file:
                convert.store_basis(obj.data, self.key, basis)
        cache = basis_cache(obj)
        cache.put(self.key, basis)
        if self.origin == "cached":
            cache.hits += 1
        elif self.origin == "stored":
            cache.stored += 1
        else:
            cache.misses += 1
        seconds = time.perf_counter() - self.started
        settings = obj.eigengrad
        settings.last_operation = self.label
        settings.last_seconds = seconds
        settings.last_summary = summary
        settings.last_basis = {"cached": "cached", "stored": "from file", "computed": "computed"}[self.origin]
        settings.last_scale = self.scale or ""
        self.report({"INFO"}, f"{self.label}: {summary} in {seconds:.2f} s (basis {settings.last_basis})")
        return {"FINISHED"}


def _show_status(context, text) -> None:
    workspace = getattr(context, "workspace", None)
    if workspace is not None:
        workspace.status_text_set(text)


_SKIP = {"options": {"SKIP_SAVE"}}
#: Operator properties that, when not given, take the scene's settings.
_SCENE_SETTINGS = ("n_eigs", "n_function", "n_embed", "k", "laplacian", "use_deformed",
                   "reuse_rest_basis", "as_curves", "length_scale")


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
    #: The source functions the computation needs, in order.
    sources = ("source",)
    #: Name of the stage after the basis, in the status bar.
    stage = "compute"

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type in convert.SUPPORTED_TYPES

    @classmethod
    def gather_options(cls, context, given: dict) -> dict:
        """Every option as a plain value: those given, else the panel's settings (the scene's
        scale controls, the object's sources), else the property's default."""
        rna = getattr(bpy.ops.eigengrad, cls.bl_idname.split(".")[1]).get_rna_type()
        names = [p.identifier for p in rna.properties if p.identifier != "rna_type"]
        unknown = set(given) - set(names)
        if unknown:
            raise TypeError(f"{cls.bl_idname} has no options {sorted(unknown)}")
        scene_settings = context.scene.eigengrad
        obj = context.active_object
        options = {}
        for name in names:
            if name in given:
                options[name] = given[name]
            elif name in _SCENE_SETTINGS:
                options[name] = getattr(scene_settings, name)
            elif (name in cls._object_settings and obj is not None
                  and obj.type in convert.SUPPORTED_TYPES):
                options[name] = getattr(obj.eigengrad, name)
            else:
                options[name] = rna.properties[name].default
        return options

    def _given(self) -> dict:
        return {name: getattr(self, name) for name in self.properties.bl_rna.properties.keys()
                if name != "rna_type" and self.properties.is_property_set(name)}

    def _prepare(self, context):
        try:
            return Solve.prepare(type(self), context, report=self.report, **self._given())
        except ValueError as exc:
            self.report({"ERROR"}, f"{self.bl_label}: {exc}")
            return None

    def execute(self, context):
        solve = self._prepare(context)
        if solve is None:
            return {"CANCELLED"}
        solve.run_here(context.window_manager)
        return solve.finish(context)

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        solve = self._solve = self._prepare(context)
        if solve is None:
            return {"CANCELLED"}
        solve.start(context)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        return self._solve.step(context, event.type)

    def cancel(self, context):
        # Blender ends the modal operator (the window closes, a new file is loaded).
        self._solve.cancel(context)

    @staticmethod
    def compute(options, geometry, functions, basis, pose):
        raise NotImplementedError

    @staticmethod
    def write(context, obj, geometry, result, options) -> str:
        raise NotImplementedError


class EIGENGRAD_OT_gradient(_EigengradOperator, bpy.types.Operator):
    """Eigen-gradient of a function at every point (attributes eigengrad_gradient and
    eigengrad_magnitude), optionally drawn as a Curves object"""

    bl_idname = "eigengrad.gradient"
    bl_label = "Eigen-Gradient"
    stage = "gradient"

    as_curves: BoolProperty(name="Draw as Curves", default=True, **_SKIP,
                            description="Also make a Curves object <object>_gradient with one "
                                        "segment per point along the gradient")
    length_scale: FloatProperty(name="Segment Length", default=0.0, min=0.0, subtype="DISTANCE", **_SKIP,
                                description="Length of the longest segment "
                                            "(0: 1.5 times the mean point spacing)")

    @staticmethod
    def compute(options, geometry, functions, basis, pose):
        n_function, n_embed = _count(options["n_function"]), _count(options["n_embed"])
        grad, inferred = gradient_and_scale(basis, functions[0], n_function=n_function, n_embed=n_embed,
                                            k=_count(options["k"]), points=pose)
        length = options["length_scale"] if options["length_scale"] > 0 else None
        starts, ends, magnitude = pipeline.gradient_segments(geometry.shown, grad, length)
        return (grad, magnitude, starts, ends, basis.d0), pipeline.scale_summary(basis, inferred, n_function, pose)

    @staticmethod
    def write(context, obj, geometry, result, options) -> str:
        grad, magnitude, starts, ends, spacing = result
        convert.write_point_attribute(obj, convert.GRADIENT_ATTRIBUTE, "FLOAT_VECTOR", grad)
        convert.write_point_attribute(obj, convert.MAGNITUDE_ATTRIBUTE, "FLOAT", magnitude)
        if options["as_curves"]:
            segments = list(np.stack([starts, ends], axis=1))
            convert.make_curves(f"{obj.name}_gradient", obj, segments, radius=0.06 * spacing,
                                material_name="eigengrad_gradient", colour=(0.05, 0.05, 0.05, 1.0),
                                point_values={convert.MAGNITUDE_ATTRIBUTE: np.repeat(magnitude, 2)})
        return f"gradient of {options['source']} at {grad.shape[0]} points"


class EIGENGRAD_OT_critical_points(_EigengradOperator, bpy.types.Operator):
    """Minima, saddles and maxima of a function (attribute eigengrad_critical: 0 none,
    1 minimum, 2 saddle, 3 maximum) and an object of markers coloured by kind"""

    bl_idname = "eigengrad.critical_points"
    bl_label = "Critical Points"
    stage = "critical points"

    marker_size: FloatProperty(name="Marker Size", default=0.0, min=0.0, subtype="DISTANCE",
                               description="Size of the markers (0: the mean point spacing)")
    rule: EnumProperty(name="Rule", default="INDEX", items=(
        ("INDEX", "Index", "Piecewise-linear index on each point's fan of neighbours, merged per "
                           "neighbourhood: keeps the Euler characteristic"),
        ("MAGNITUDE", "Magnitude", "The paper's rule read literally: smallest gradient among the "
                                   "neighbours, near zero")))

    @staticmethod
    def compute(options, geometry, functions, basis, pose):
        n_function = _count(options["n_function"])
        found = eigengrad.critical_points(basis, functions[0], n_function=n_function, k=_count(options["k"]), points=pose,
                                          rule=options["rule"].lower())
        return (found, basis.d0), pipeline.scale_summary(basis, found.scale, n_function, pose)

    @staticmethod
    def write(context, obj, geometry, result, options) -> str:
        found, spacing = result
        convert.write_point_attribute(obj, convert.CRITICAL_ATTRIBUTE, "INT", found.labels)
        size = options["marker_size"] if options["marker_size"] > 0 else spacing
        convert.make_markers(f"{obj.name}_critical", obj, geometry.shown[found.indices],
                             found.kinds, size)
        return f"critical points of {options['source']}: {pipeline.critical_summary(found.codes, found.multiplicity)}"


class EIGENGRAD_OT_jacobi_set(_EigengradOperator, bpy.types.Operator):
    """Jacobi set of two functions (attribute eigengrad_jacobi) and a Curves object through it"""

    bl_idname = "eigengrad.jacobi_set"
    bl_label = "Jacobi Set"
    stage = "Jacobi set"

    second_source: StringProperty(name="Second Function", default="POSITION_Y", **_SKIP,
                                  description="The second function: a float POINT attribute, a "
                                              "vertex group, or POSITION_X / _Y / _Z")
    _object_settings = ("source", "second_source")
    sources = ("source", "second_source")

    @staticmethod
    def compute(options, geometry, functions, basis, pose):
        f, g = functions
        n_function = _count(options["n_function"])
        found = eigengrad.jacobi_set(basis, f, g, n_function=n_function, k=_count(options["k"]), points=pose,
                                     normals=geometry.normals)
        return (found, basis.d0), pipeline.scale_summary(basis, found.scale, n_function, pose)

    @staticmethod
    def write(context, obj, geometry, result, options) -> str:
        found, spacing = result
        convert.write_point_attribute(obj, convert.JACOBI_ATTRIBUTE, "BOOLEAN", found.mask)
        polylines = [geometry.shown[line] for line in found.polylines if len(line)]
        convert.make_curves(f"{obj.name}_jacobi", obj, polylines, radius=0.15 * spacing,
                            material_name="eigengrad_jacobi", colour=(1.0, 0.75, 0.05, 1.0))
        return (f"Jacobi set of {options['source']} and {options['second_source']}: "
                f"{len(found.indices)} points on {len(polylines)} curves")


classes = (EIGENGRAD_OT_gradient, EIGENGRAD_OT_critical_points, EIGENGRAD_OT_jacobi_set)


def register_handlers() -> None:
    if _clear_caches_on_load not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(_clear_caches_on_load)


def unregister_handlers() -> None:
    if _clear_caches_on_load in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_clear_caches_on_load)
