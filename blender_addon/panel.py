"""The sidebar panel (3D viewport, tab "Eigengrad")."""

from __future__ import annotations

import bpy

from . import convert


class VIEW3D_PT_eigengrad(bpy.types.Panel):
    bl_label = "Eigengrad"
    bl_idname = "VIEW3D_PT_eigengrad"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Eigengrad"

    def draw(self, context):
        layout = self.layout
        obj = context.active_object
        if obj is None or obj.type not in convert.SUPPORTED_TYPES:
            layout.label(text="Select a mesh or point cloud", icon="INFO")
            return
        scene_settings = context.scene.eigengrad
        settings = obj.eigengrad

        col = layout.column(align=True)
        col.label(text="Functions")
        col.prop(settings, "source", text="")
        col.prop(settings, "second_source", text="Second")

        col = layout.column(align=True)
        col.label(text="Scale")
        col.prop(scene_settings, "laplacian")
        col.prop(scene_settings, "n_eigs")
        col.prop(scene_settings, "n_function")
        col.prop(scene_settings, "n_embed")
        col.prop(scene_settings, "k")
        stored = obj.data.get(convert.BASIS_PROPERTY)
        if stored is not None:
            col.label(text=f"Basis in file: {stored.get('n_eigs', '?')} eigenpairs", icon="FILE_BLEND")

        col = layout.column(align=True)
        col.prop(scene_settings, "use_deformed")
        sub = col.row()
        sub.enabled = scene_settings.use_deformed
        sub.prop(scene_settings, "reuse_rest_basis")
        col.prop(scene_settings, "as_curves")
        col.prop(scene_settings, "length_scale")
        col.prop(scene_settings, "keep_basis_in_file")

        col = layout.column(align=True)
        col.operator("eigengrad.gradient", icon="FORCE_MAGNETIC")
        col.operator("eigengrad.critical_points", icon="DECORATE_KEYFRAME")
        col.operator("eigengrad.jacobi_set", icon="IPO_EASE_IN_OUT")

        if settings.last_operation:
            box = layout.box()
            box.label(text=f"{settings.last_operation}: {settings.last_seconds:.2f} s "
                           f"(basis {settings.last_basis})")
            box.label(text=settings.last_summary)
            if settings.last_scale:
                # What the adaptive default (K1 = 0) inferred: noise, K1, kept fraction.
                box.label(text=settings.last_scale)


classes = (VIEW3D_PT_eigengrad,)
