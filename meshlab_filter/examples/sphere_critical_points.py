"""Critical points of an analytic function on a sphere, in a PyMeshLab MeshSet.

An icosphere is put into a MeshSet with an analytic function as its vertex quality: ``xyz``
(4 minima, 6 saddles, 4 maxima, spherical harmonics of degree 3 only) or the paper's figure 7
function ``sin(theta) sin(6 theta) sin(2 phi)`` (degree up to 8, which needs N >= 100). The
eigen-gradient of the quality is compared with the exact gradient, the critical points are
found (selected on the sphere and copied into a second mesh of the MeshSet), and their counts
are checked against the sphere's Euler characteristic: minima - saddles + maxima = 2 for any
Morse function on a sphere. Both meshes are saved as PLY files.

    python sphere_critical_points.py --subdivisions 4 --n-eigs 60 --output sphere.ply
    python sphere_critical_points.py --function fig7 --n-eigs 100
"""

import argparse
import os
import sys

import numpy as np
import pymeshlab

from eigengrad import meshlab_filter as egm
from eigengrad import shapes


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--subdivisions", type=int, default=4, help="icosphere level (4: 2562 vertices)")
    parser.add_argument("--n-eigs", type=int, default=60)
    parser.add_argument("--function", choices=("xyz", "fig7"), default="xyz")
    parser.add_argument("--output", default="sphere.ply")
    args = parser.parse_args(argv)

    vertices, faces = shapes.icosphere(args.subdivisions)
    if args.function == "fig7":
        f, exact = shapes.spherical_function_fig7(vertices)
    else:
        f = shapes.FUNCTIONS["xyz"].value(vertices)
        exact = shapes.surface_gradient(shapes.FUNCTIONS["xyz"], vertices)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces.astype(np.int32), v_scalar_array=f),
                "sphere")

    measures = egm.eigen_gradient(ms, source="quality", n_eigs=args.n_eigs, colorize=True)
    gradient = ms.current_mesh().vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE)
    relative = 100 * np.linalg.norm(gradient - exact) / np.linalg.norm(exact)

    # The quality now holds the magnitude: the function is passed as values from here on.
    critical = egm.critical_points(ms, source=f, n_eigs=args.n_eigs, new_mesh=True)
    euler = critical["minimum_number"] - critical["saddle_number"] + critical["maximum_number"]

    written = egm.save_mesh(ms, args.output)
    ms.set_current_mesh(critical["new_mesh_id"])
    points_path = os.path.splitext(args.output)[0] + "_critical_points.ply"
    egm.save_mesh(ms, points_path)

    print(f"sphere, f = {args.function}: {measures['vertex_number']} vertices, N = {measures['n_eigs']}, "
          f"eigen-gradient L2 error {relative:.2f}%")
    print(f"critical points: {critical['minimum_number']} minima, {critical['saddle_number']} saddles, "
          f"{critical['maximum_number']} maxima; minima - saddles + maxima = {euler} (sphere: 2)")
    print(f"wrote {written['path']} and {points_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
