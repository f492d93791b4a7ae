"""The Blender operator's modal run on a large mesh: how long it takes, and whether the window's
event loop keeps running while the worker solves.

Headless (the ``bpy`` module has no event loop), this script plays the window's part: it sends
the operator's modal handler one TIMER event every ``TIMER_SECONDS`` (as the window-manager
timer does) until the run ends, and records when each one was handled and in which stage the
worker was. A handler call that comes late means the main thread was starved.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/blender_modal.py --vertices 200000

prints a markdown block for RESULTS.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
# bpy and the add-on are imported in main(): the eigensolve's child process imports this file
# again (as multiprocessing's spawn does with a main script), and must not need bpy.


def torus(n_vertices: int):
    """A closed torus (R = 3, r = 1) of about ``n_vertices`` vertices, as quads."""
    minor = max(8, int(round(np.sqrt(n_vertices / 2.5))))
    major = max(8, int(round(n_vertices / minor)))
    u, v = np.meshgrid(np.arange(major) * 2 * np.pi / major, np.arange(minor) * 2 * np.pi / minor, indexing="ij")
    x = (3 + np.cos(v)) * np.cos(u)
    y = (3 + np.cos(v)) * np.sin(u)
    z = np.sin(v)
    vertices = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i, j = np.meshgrid(np.arange(major), np.arange(minor), indexing="ij")
    a = i * minor + j
    b = ((i + 1) % major) * minor + j
    c = ((i + 1) % major) * minor + (j + 1) % minor
    d = i * minor + (j + 1) % minor
    quads = np.stack([a, b, c, d], axis=-1).reshape(-1, 4)
    return vertices, quads


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vertices", type=int, default=200_000)
    parser.add_argument("--n-eigs", type=int, default=100)
    args = parser.parse_args(argv)
    global bpy, operators
    import bpy

    import blender_addon
    from blender_addon import operators

    bpy.ops.wm.read_factory_settings(use_empty=True)
    blender_addon.register()
    vertices, quads = torus(args.vertices)
    mesh = bpy.data.meshes.new("torus")
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.astype(np.float32).ravel())
    mesh.loops.add(quads.size)
    mesh.loops.foreach_set("vertex_index", quads.astype(np.int32).ravel())
    mesh.polygons.add(len(quads))
    mesh.polygons.foreach_set("loop_start", (4 * np.arange(len(quads))).astype(np.int32))
    mesh.update()
    obj = bpy.data.objects.new("torus", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj

    started = time.perf_counter()
    solve = operators.Solve.prepare(operators.EIGENGRAD_OT_gradient, bpy.context, source="POSITION_Z",
                                    n_eigs=args.n_eigs, as_curves=False)
    read = time.perf_counter() - started
    solve.start(bpy.context)
    calls = []  # (time handled, stage)
    status = {"RUNNING_MODAL"}
    while status == {"RUNNING_MODAL"}:
        time.sleep(operators.TIMER_SECONDS)
        before = time.perf_counter()
        stage = solve.progress.stage
        status = solve.step(bpy.context, "TIMER")
        calls.append((before, stage, time.perf_counter() - before))
    total = time.perf_counter() - started
    gaps = np.diff([c[0] for c in calls]) - operators.TIMER_SECONDS
    stages = {}
    for _, stage, _ in calls:
        stages[stage] = stages.get(stage, 0) + 1
    handler_ms = 1000 * np.array([c[2] for c in calls[:-1]])
    print(f"### Blender modal run, {len(vertices):,} vertices (torus), N = {args.n_eigs}\n")
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared with other "
          f"jobs, loaded), OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}, "
          f"bpy {bpy.app.version_string}\n")
    print(f"- result: {sorted(status)}, {obj.eigengrad.last_summary!r}")
    print(f"- total {total:.1f} s: reading the object on the main thread {read:.2f} s; worker stages "
          + ", ".join(f"{k} {v:.1f} s" for k, v in solve.progress.timings.items()))
    print(f"- modal handler calls (timer every {operators.TIMER_SECONDS} s): {len(calls)} in all, "
          f"{solve.calls_during_eigensolve} while the worker was in the eigensolve; per stage: "
          + ", ".join(f"{k or 'starting'} {v}" for k, v in stages.items()))
    print(f"- lateness of a handler call beyond the timer period: median {1000 * np.median(gaps):.1f} ms, "
          f"95th percentile {1000 * np.percentile(gaps, 95):.1f} ms, max {1000 * gaps.max():.0f} ms")
    print(f"- time in the handler while running: median {np.median(handler_ms):.2f} ms, max {handler_ms.max():.1f} ms")
    print(f"- last status text: {solve.status_history[-1]!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
