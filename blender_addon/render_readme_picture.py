"""Render the README's picture headless with the bpy module: a function on a sphere shaded by
its eigen-gradient magnitude, the gradient field drawn as curves, and the critical points.

    python blender_addon/render_readme_picture.py [OUTPUT.png] [--engine CYCLES|BLENDER_WORKBENCH]

The add-on is registered from this folder, so the picture shows what the operators produce.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import bpy  # first: other packages' bundled libraries can clash with Blender's

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import blender_addon  # noqa: E402


def _magnitude_material(obj, low, high):
    """A material that maps the eigengrad_magnitude attribute onto a colour ramp."""
    mat = bpy.data.materials.new("magnitude")
    if not mat.node_tree and hasattr(mat, "use_nodes"):
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes["Principled BSDF"]
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_name = "eigengrad_magnitude"
    remap = nodes.new("ShaderNodeMapRange")
    remap.inputs["From Min"].default_value = low
    remap.inputs["From Max"].default_value = high
    ramp = nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (0.02, 0.05, 0.25, 1.0)
    ramp.color_ramp.elements[1].color = (1.0, 0.85, 0.35, 1.0)
    middle = ramp.color_ramp.elements.new(0.5)
    middle.color = (0.75, 0.20, 0.35, 1.0)
    links.new(attr.outputs["Fac"], remap.inputs["Value"])
    links.new(remap.outputs["Result"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.6
    obj.data.materials.append(mat)


def build_scene():
    from eigengrad import shapes

    bpy.ops.wm.read_factory_settings(use_empty=True)
    vertices, faces = shapes.icosphere(4)
    mesh = bpy.data.meshes.new("sphere")
    mesh.from_pydata(vertices.tolist(), [], faces.tolist())
    mesh.shade_smooth()
    obj = bpy.data.objects.new("sphere", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    values = shapes.FUNCTIONS["f2"].value(vertices)
    attr = mesh.attributes.new("f2", "FLOAT", "POINT")
    attr.data.foreach_set("value", values.astype("float32"))

    bpy.ops.eigengrad.gradient(source="f2", n_eigs=100, length_scale=0.09)
    bpy.ops.eigengrad.critical_points(source="f2", n_eigs=100, marker_size=0.05)
    magnitudes = [d.value for d in mesh.attributes["eigengrad_magnitude"].data]
    _magnitude_material(obj, min(magnitudes), max(magnitudes))

    scene = bpy.context.scene
    cam_data = bpy.data.cameras.new("camera")
    cam_data.lens = 52
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = (3.2, -3.4, 2.3)
    direction = -cam.location
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 3.5
    sun.rotation_euler = (math.radians(40), math.radians(10), math.radians(35))
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("world")
    world.color = (0.9, 0.9, 0.92)
    if not world.node_tree and hasattr(world, "use_nodes"):
        world.use_nodes = True
    background = world.node_tree.nodes.get("Background")
    if background is not None:
        background.inputs["Color"].default_value = (0.85, 0.86, 0.9, 1.0)
        background.inputs["Strength"].default_value = 0.6
    scene.world = world
    return obj


def render(output: Path, engine: str, width: int, height: int, samples: int) -> float:
    scene = bpy.context.scene
    scene.render.engine = engine
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.view_settings.view_transform = "Standard"  # the colour ramp's colours as given
    scene.render.filepath = str(output)
    if engine == "CYCLES":
        scene.cycles.device = "CPU"
        scene.cycles.samples = samples
        scene.cycles.use_denoising = True
    else:
        scene.display.shading.light = "STUDIO"
        scene.display.shading.color_type = "MATERIAL"
    started = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    return time.perf_counter() - started


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("output", nargs="?", type=Path, default=HERE / "docs" / "gradient_field.png")
    parser.add_argument("--engine", default="CYCLES", choices=("CYCLES", "BLENDER_WORKBENCH"))
    parser.add_argument("--size", type=int, nargs=2, default=(900, 640), metavar=("W", "H"))
    parser.add_argument("--samples", type=int, default=32)
    args = parser.parse_args(argv)
    blender_addon.register()
    obj = build_scene()
    seconds = render(args.output.resolve(), args.engine, *args.size, args.samples)
    print(f"{obj.eigengrad.last_summary}; rendered {args.output} with {args.engine} in {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
