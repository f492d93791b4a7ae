"""Eigen-gradient of the height on the Stanford bunny that ships with PyMeshLab.

The bunny is simplified with MeshLab's quadric edge collapse, the eigen-gradient of its height
(the y coordinate) is computed on the MeshSet, and it is compared with the exact surface
gradient: the tangential part of the unit vector along y, with the normals of the full-resolution
bunny. The piecewise-linear gradient of the same mesh is printed beside it. The critical points
of the height are found as well, and the result is saved as a PLY that MeshLab opens with the
magnitude as vertex quality, colours, and the critical points selected.

    python bunny_height_gradient.py --vertices 3000 --n-eigs 60 --output bunny_height.ply
"""

import argparse
import sys

import numpy as np
import pymeshlab
from scipy.spatial import cKDTree

import eigengrad as eg
from eigengrad import meshlab_filter as egm
from eigengrad.normals import mesh_vertex_normals


def exact_height_gradient(ms, dense_vertices, dense_faces):
    """Tangential part of e_y at the current mesh's vertices, normals from the dense mesh."""
    vertices, _ = egm.mesh_arrays(ms)
    normals = mesh_vertex_normals(dense_vertices, dense_faces)[cKDTree(dense_vertices).query(vertices)[1]]
    up = np.array([0.0, 1.0, 0.0])
    return up - (normals @ up)[:, None] * normals


def errors(estimate, exact):
    """Relative L2 error (%) and median angle (degrees) of a vector field."""
    relative = 100 * np.linalg.norm(estimate - exact) / np.linalg.norm(exact)
    cosine = np.sum(estimate * exact, axis=1) / (np.linalg.norm(estimate, axis=1) * np.linalg.norm(exact, axis=1))
    return relative, float(np.median(np.degrees(np.arccos(np.clip(cosine, -1, 1)))))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--vertices", type=int, default=3000, help="vertices after simplification")
    parser.add_argument("--n-eigs", type=int, default=60)
    parser.add_argument("--output", default="bunny_height.ply")
    args = parser.parse_args(argv)

    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, egm.sample_mesh_path("bunny.obj"))
    egm.clean_mesh(ms)
    dense_vertices, dense_faces = egm.mesh_arrays(ms)
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=2 * args.vertices, preservenormal=True)
    egm.clean_mesh(ms)

    measures = egm.eigen_gradient(ms, source="y", n_eigs=args.n_eigs, colorize=True)
    gradient = ms.current_mesh().vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE)
    exact = exact_height_gradient(ms, dense_vertices, dense_faces)
    vertices, faces = egm.mesh_arrays(ms)
    piecewise_linear = eg.mesh_gradient(vertices, faces, vertices[:, 1])

    critical = egm.critical_points(ms, source="y", n_eigs=args.n_eigs)
    written = egm.save_mesh(ms, args.output)

    print(f"bunny: {measures['vertex_number']} vertices, {measures['laplacian']} Laplacian, N = {measures['n_eigs']}")
    print("gradient of the height against the exact surface gradient:")
    print("  eigen-gradient    L2 %.2f%%  median angle %.2f deg" % errors(gradient, exact))
    print("  piecewise-linear  L2 %.2f%%  median angle %.2f deg" % errors(piecewise_linear, exact))
    print(f"critical points of the height: {critical['minimum_number']} minima, "
          f"{critical['saddle_number']} saddles, {critical['maximum_number']} maxima (selected)")
    print(f"wrote {written['path']} with {', '.join(written['attributes'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
