"""Settings: the scale controls on the scene (``scene.eigengrad``), the source pickers and the
last run's report on each object (``object.eigengrad``)."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from . import convert

LAPLACIAN_ITEMS = (
    ("AUTO", "Auto", "Mesh Laplacian when the object has faces, point-cloud Laplacian otherwise"),
    ("MESH", "Mesh", "Mesh-Laplace operator of the triangles (n-gons are triangulated)"),
    ("POINTS", "Points", "Voronoi-Laplace operator of the points alone"),
)

# Blender keeps only pointers to the strings of dynamic enum items: hold them here.
_source_items_keepalive: list = []


def _source_items(self, context):
    obj = self.id_data if isinstance(self.id_data, bpy.types.Object) else None
    icons = {"coordinate": "EMPTY_AXIS", "attribute": "SPREADSHEET", "vertex group": "GROUP_VERTEX"}
    items = [(name, name, f"{kind}: {name}", icons[kind], i)
             for i, (name, kind) in enumerate(convert.available_sources(obj))]
    _source_items_keepalive[:] = items
    return items


# Shared between the scene settings and the operators, so that both offer the same controls.
# The operators' copies are SKIP_SAVE: a value not given then comes from the panel's settings
# rather than from the previous run.
def n_eigs_property(**options):
    return IntProperty(name="Eigenpairs (N)", default=100, min=2, soft_max=300, **options,
                       description="Eigenpairs of the Laplacian in the spectral basis (the paper uses 100)")


def n_function_property(**options):
    return IntProperty(name="Function K1", default=0, min=0, **options,
                       description="Eigenvectors used for the function; fewer smooth it (0: all N)")


def n_embed_property(**options):
    return IntProperty(name="Embedding K2", default=0, min=0, **options,
                       description="Eigenvectors of the embedding, K1 <= K2 <= N (0: all N)")


def k_property(**options):
    return IntProperty(name="Neighbours k", default=0, min=0, soft_max=30, **options,
                       description="Neighbours of the tangent-plane fits (0: automatic, 10 where the "
                                   "function is clean to 15 where it is noisy, the paper's 10 with K1 set)")


def laplacian_property(**options):
    return EnumProperty(name="Laplacian", items=LAPLACIAN_ITEMS, default="AUTO", **options,
                        description="Which discrete Laplace operator gives the spectral basis")


def use_deformed_property(**options):
    return BoolProperty(name="Deformed Shape", default=False, **options,
                        description="Use the evaluated shape (shape keys, armature) instead of the "
                                    "rest positions of the object's data")


def reuse_rest_basis_property(**options):
    return BoolProperty(name="Reuse Rest Basis", default=True, **options,
                        description="With the deformed shape, keep the rest pose's spectral basis "
                                    "and only refit the tangent planes (for near-isometric poses)")


class EigengradSceneSettings(bpy.types.PropertyGroup):
    n_eigs: n_eigs_property()
    n_function: n_function_property()
    n_embed: n_embed_property()
    k: k_property()
    laplacian: laplacian_property()
    use_deformed: use_deformed_property()
    reuse_rest_basis: reuse_rest_basis_property()
    as_curves: BoolProperty(name="Draw as Curves", default=True,
                            description="Also make a Curves object with one segment per point")
    length_scale: FloatProperty(name="Segment Length", default=0.0, min=0.0, subtype="DISTANCE",
                                description="Length of the longest gradient segment "
                                            "(0: 1.5 times the mean point spacing)")


    keep_basis_in_file: BoolProperty(
        name="Keep Basis in File", default=True,
        description="Store each computed spectral basis on the object's data, saved with the "
                    ".blend file, so that a reopened file reuses it (N x points doubles: "
                    "80 MB for 100,000 points and N = 100)")


class EigengradObjectSettings(bpy.types.PropertyGroup):
    source: EnumProperty(name="Function", items=_source_items, default=0,
                         description="The scalar function: a coordinate, a float point attribute "
                                     "or a vertex group")
    second_source: EnumProperty(name="Second Function", items=_source_items, default=1,
                                description="The second function of a Jacobi set")
    last_operation: StringProperty(name="Last Run", default="")
    last_seconds: FloatProperty(name="Seconds", default=0.0)
    last_summary: StringProperty(name="Result", default="")
    last_basis: StringProperty(name="Basis", default="")
    last_scale: StringProperty(name="Inferred Scale", default="",
                               description="The noise and scale the adaptive default (K1 = 0) "
                                           "inferred for the function of the last run")


classes = (EigengradSceneSettings, EigengradObjectSettings)


def register_properties():
    bpy.types.Scene.eigengrad = bpy.props.PointerProperty(type=EigengradSceneSettings)
    bpy.types.Object.eigengrad = bpy.props.PointerProperty(type=EigengradObjectSettings)


def unregister_properties():
    del bpy.types.Object.eigengrad
    del bpy.types.Scene.eigengrad
