"""Which mesh I/O library reads the formats users bring, vertex for vertex: trimesh and meshio
against PyMeshLab's reading (the reference: MeshLab's own reader) on PyMeshLab's sample meshes
and OFF/STL copies of them written by PyMeshLab.

    python benchmarks/mesh_readers.py [--output benchmarks/mesh_readers.md]

"same" means the same vertex count, the same positions in the same order (to 1e-5 of the
extent) and the same triangles; STL is compared after merging equal corners.
"""

import argparse
import importlib.metadata
import os
import tempfile
import time
import warnings

import numpy as np
from report import print_table


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default=os.path.join(os.path.dirname(__file__), "mesh_readers.md"))
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore")
    import pymeshlab

    readers = {}
    try:
        import trimesh

        def read_trimesh(path):
            m = trimesh.load(path, process=False, force="mesh", maintain_order=True, skip_materials=True)
            return np.asarray(m.vertices), np.asarray(m.faces)

        readers[f"trimesh {trimesh.__version__}"] = read_trimesh
    except ImportError:
        pass
    try:
        import meshio

        def read_meshio(path):
            m = meshio.read(path)
            tri = [c.data for c in m.cells if c.type == "triangle"]
            return m.points, np.vstack(tri) if tri else np.zeros((0, 3), int)

        readers[f"meshio {meshio.__version__}"] = read_meshio
    except ImportError:
        pass

    folder = os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes")
    files = [os.path.join(folder, name) for name in
             ("airplane.obj", "bunny.obj", "bunny10k_textured.obj", "cow.obj", "cube.obj", "bone.ply")]
    scratch = tempfile.mkdtemp()
    for name in ("bunny.obj", "cow.obj"):
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(os.path.join(folder, name))
        for ext in ("off", "stl"):
            files.append(os.path.join(scratch, name.replace(".obj", f".{ext}")))
            ms.save_current_mesh(files[-1])

    def reference(path):
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(path)
        m = ms.current_mesh()
        return m.vertex_matrix(), m.face_matrix()

    def merged(v, f):
        _, first, inverse = np.unique(v, axis=0, return_index=True, return_inverse=True)
        order = np.argsort(first)
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        return v[first[order]], rank[inverse.reshape(-1)][f]

    def compare(path, v, f, rv, rf):
        if path.endswith(".stl"):
            v, f = merged(v, f)
            rv, rf = merged(rv, rf)
        if v.shape != rv.shape:
            return f"{v.shape[0]} vertices (reference {rv.shape[0]})"
        if f.shape != rf.shape:
            return f"{f.shape[0]} triangles (reference {rf.shape[0]})"
        if np.abs(v - rv).max() > 1e-5 * np.ptp(rv):
            return "other positions or order"
        if not np.array_equal(np.sort(f, 1), np.sort(rf, 1)):
            return "other triangles"
        return "same"

    lines = ["# Mesh readers on the formats users bring", "",
             "`python benchmarks/mesh_readers.py`: each library's reading against PyMeshLab's "
             f"(pymeshlab {importlib.metadata.version('pymeshlab')}); seconds include the first import's warm-up only "
             "for the first file.", "",
             "| file | reference V / F | " + " | ".join(readers) + " |",
             "|---|---|" + "---|" * len(readers)]
    for path in files:
        rv, rf = reference(path)
        cells = []
        for read in readers.values():
            start = time.perf_counter()
            try:
                v, f = read(path)
                verdict = compare(path, np.asarray(v, float), np.asarray(f, int), rv, rf)
            except (Exception, SystemExit) as exc:  # meshio exits on some files it cannot read
                verdict = f"error: {type(exc).__name__}"
            cells.append(f"{verdict} ({time.perf_counter() - start:.2f} s)")
        lines.append(f"| {os.path.basename(path)} | {rv.shape[0]} / {rf.shape[0]} | " + " | ".join(cells) + " |")
    print_table(lines, args.output, append=False)


if __name__ == "__main__":
    main()
