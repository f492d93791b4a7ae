"""Eigengrad for Blender: eigen-gradients, critical points and Jacobi sets of functions on mesh
and point-cloud objects (Luo, Safa and Wang, SGP 2009), from the 3D viewport's sidebar
(tab "Eigengrad") or the operators ``eigengrad.gradient``, ``eigengrad.critical_points`` and
``eigengrad.jacobi_set``. The numerical work is done by the ``eigengrad`` package bundled as a
wheel."""

import bpy

from . import operators, panel, properties

classes = properties.classes + operators.classes + panel.classes


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    properties.register_properties()
    operators.register_handlers()


def unregister():
    operators.unregister_handlers()
    properties.unregister_properties()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
    operators.clear_caches()
