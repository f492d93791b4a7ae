"""Gradient and Jacobi set on a point cloud sampled from the cow that ships with PyMeshLab.

MeshLab's Poisson-disk sampling turns the cow into a point cloud without faces, so the
Voronoi-Laplace (point-cloud) operator is used. The cow stands along z with y up. The
eigen-gradient of the height y is compared with the exact surface gradient (normals from the
cow's mesh), and the Jacobi set of the coordinates y and z is found. For those two functions
``kappa = <grad y x grad z, n> = n_x``: the Jacobi set is the contour generator seen from the
side, along x (where the normal is perpendicular to x), which the example checks through the
normals at the Jacobi points. The cloud is saved as a PLY with the Jacobi points selected, and
the set as polylines in an OBJ (PyMeshLab writes edges to OBJ, not to PLY).

    python cow_point_cloud_jacobi.py --points 3000 --n-eigs 60 --output cow_points.ply
"""

import argparse
import os
import sys

import numpy as np
import pymeshlab
from scipy.spatial import cKDTree

from eigengrad import meshlab_filter as egm
from eigengrad.normals import mesh_vertex_normals


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--points", type=int, default=3000, help="Poisson-disk samples (about)")
    parser.add_argument("--n-eigs", type=int, default=60)
    parser.add_argument("--output", default="cow_points.ply")
    args = parser.parse_args(argv)

    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, egm.sample_mesh_path("cow.obj"))
    egm.clean_mesh(ms)
    mesh_vertices, mesh_faces = egm.mesh_arrays(ms)
    ms.generate_sampling_poisson_disk(samplenum=args.points, exactnumflag=True)  # new current mesh
    points, faces = egm.mesh_arrays(ms)
    assert faces is None, "Poisson-disk sampling gives a point cloud"
    normals = mesh_vertex_normals(mesh_vertices, mesh_faces)[cKDTree(mesh_vertices).query(points)[1]]

    measures = egm.eigen_gradient(ms, source="y", n_eigs=args.n_eigs, colorize=True)
    gradient = ms.current_mesh().vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE)
    up = np.array([0.0, 1.0, 0.0])
    exact = up - (normals @ up)[:, None] * normals
    relative = 100 * np.linalg.norm(gradient - exact) / np.linalg.norm(exact)

    jacobi = egm.jacobi_set(ms, source="y", second_source="z", n_eigs=args.n_eigs, new_mesh=True)
    on_set = ms.current_mesh().vertex_custom_scalar_attribute_array(egm.JACOBI_ATTRIBUTE) > 0
    written = egm.save_mesh(ms, args.output)
    ms.set_current_mesh(jacobi["new_mesh_id"])
    lines_path = os.path.splitext(args.output)[0] + "_jacobi_set.obj"
    egm.save_mesh(ms, lines_path)

    print(f"cow point cloud: {measures['vertex_number']} points, {measures['laplacian']} Laplacian, "
          f"N = {measures['n_eigs']}")
    print(f"eigen-gradient of the height y: L2 error {relative:.2f}% against the exact surface gradient")
    print(f"Jacobi set of y and z: {jacobi['jacobi_number']} points in {jacobi['polyline_number']} polylines; "
          f"median |n_x| {np.median(np.abs(normals[on_set, 0])):.3f} on the set, "
          f"{np.median(np.abs(normals[:, 0])):.3f} over the cloud")
    print(f"wrote {written['path']} and {lines_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
