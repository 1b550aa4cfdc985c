"""
Benchmark the planner's gripper collision queries: culled fcl versus fcl on the whole mesh.

For every real mesh of ../shared/meshes, plans once with the default gripper while recording
every box ``ObjectGeometry.box_collides`` is asked about (the finger and palm boxes of the
candidates that reach the collision check, the robustness samples' included), then answers the
same boxes, in the same process:

- baseline: python-fcl against the BVH of the whole mesh (its build, once per mesh, included);
- flat cull: the previous design, the brute-force cull over every vertex and face
  (``box_cull.box_cull_reference``), then fcl on the straddling triangles;
- culled: ``box_collides``, the same cull walking the chunk hierarchy, then fcl on the same
  triangles (the ``ObjectGeometry``, which every design builds for the pad-closing rays, is not
  timed; the hierarchy's build is, in its own column).

Prints the answers' agreement (of both culls with the baseline) and the times (best of
``--repeat``), with the ratios. One core (the BLAS thread variables are set before numpy is
imported).

Usage::

    python bench/bench_collision.py [--meshes DIR] [--repeat N] [--only NAME ...]
"""

import argparse
import json
import os
import pathlib
import platform
import sys
import time

for _var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS', 'NUMBA_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import fcl  # noqa: E402
import numpy as np  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quadgrasp_core.geometry import box_cull, collision  # noqa: E402
from quadgrasp_core.geometry.rays import RayScene  # noqa: E402
from quadgrasp_core.grasping.planner import plan_grasps  # noqa: E402
from quadgrasp_core.gripper import DEFAULT_GRIPPER, load_gripper  # noqa: E402
from quadgrasp_core.objects import GraspableObject  # noqa: E402
import trimesh  # noqa: E402


def recorded_boxes(vertices, faces, gripper):
    """Plan once; return the decomposition's mesh and the boxes the planner queried."""
    boxes = []
    original = collision.ObjectGeometry.box_collides

    def recording(self, half, centre, rotation):
        boxes.append((np.array(half, dtype=np.float64), np.array(centre, dtype=np.float64),
                      np.array(rotation, dtype=np.float64)))
        return original(self, half, centre, rotation)

    collision.ObjectGeometry.box_collides = recording
    try:
        result = plan_grasps(GraspableObject.from_mesh(vertices, faces), gripper)
    finally:
        collision.ObjectGeometry.box_collides = original
    return result.decomposition.mesh, boxes


def whole_mesh_fcl(mesh, boxes):
    """Return (answers, seconds): BVH of the whole mesh built, then every box queried."""
    if not boxes:
        return [], 0.0  # the BVH was built on first use: not at all
    start = time.perf_counter()
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mesh.vertices), len(mesh.faces))
    bvh.addSubModel(np.asarray(mesh.vertices, dtype=np.float64),
                    np.asarray(mesh.faces, dtype=np.int32))
    bvh.endModel()
    target = fcl.CollisionObject(bvh, fcl.Transform())
    answers = []
    for half, centre, rotation in boxes:
        box = fcl.CollisionObject(fcl.Box(*(2.0 * half)), fcl.Transform(rotation, centre))
        answers.append(fcl.collide(box, target, fcl.CollisionRequest(),
                                   fcl.CollisionResult()) > 0)
    return answers, time.perf_counter() - start


def culled(geometry, boxes):
    """Return (answers, seconds) of ``ObjectGeometry.box_collides`` over the boxes."""
    start = time.perf_counter()
    answers = [bool(geometry.box_collides(*box)) for box in boxes]
    return answers, time.perf_counter() - start


def flat_culled(geometry, boxes):
    """Return (answers, seconds) of the brute-force cull, then fcl, over the boxes."""
    start = time.perf_counter()
    answers = []
    for half, centre, rotation in boxes:
        cull = box_cull.box_cull_reference(geometry._cull_vertices, geometry._cull_faces,
                                           centre, rotation, half)
        answers.append(bool(geometry._culled_answer(cull, half, centre, rotation)))
    return answers, time.perf_counter() - start


def hierarchy_seconds(geometry, repeat):
    """Return the least seconds of ``box_cull.cull_hierarchy`` on the geometry's mesh."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        box_cull.cull_hierarchy(geometry._cull_vertices, geometry._cull_faces)
        times.append(time.perf_counter() - start)
    return min(times)


def main(argv=None):
    """Run the benchmark and print a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--meshes', type=pathlib.Path,
                        default=pathlib.Path(os.environ.get(
                            'QUADGRASP_SHARED_MESHES', REPO.parent / 'shared' / 'meshes')))
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--only', nargs='*')
    args = parser.parse_args(argv)
    gripper = load_gripper(DEFAULT_GRIPPER)
    catalogue = json.loads((args.meshes / 'meshes.json').read_text())
    print(f'Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, '
          f'Python {platform.python_version()}; one core; best of {args.repeat}.\n')
    print('| object | faces | boxes | hits | agree flat, culled | whole-mesh fcl ms | '
          'flat cull ms | culled ms | whole / culled | flat / culled | hierarchy build ms |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    for entry in catalogue:
        if args.only and entry['name'] not in args.only:
            continue
        loaded = trimesh.load(str(args.meshes / entry['file']), force='mesh', process=False)
        mesh, boxes = recorded_boxes(np.asarray(loaded.vertices, dtype=np.float64),
                                     np.asarray(loaded.faces, dtype=np.int64), gripper)
        # Built in both designs (its rays close the pads): not timed.
        geometry = collision.ObjectGeometry(RayScene(mesh.vertices, mesh.faces))
        # numba kernels loaded (compiled on the very first run)
        culled(geometry, boxes[:1])
        flat_culled(geometry, boxes[:1])
        base_times, flat_times, cull_times = [], [], []
        for _ in range(args.repeat):
            reference, seconds = whole_mesh_fcl(mesh, boxes)
            base_times.append(seconds)
            flat, seconds = flat_culled(geometry, boxes)
            flat_times.append(seconds)
            mine, seconds = culled(geometry, boxes)
            cull_times.append(seconds)
        agree_flat = sum(a == b for a, b in zip(reference, flat))
        agree = sum(a == b for a, b in zip(reference, mine))
        base, slow, fast = min(base_times), min(flat_times), min(cull_times)
        ratios = f'{base / fast:.1f} | {slow / fast:.1f}' if boxes else '- | -'
        print(f"| {entry['name']} | {len(mesh.faces)} | {len(boxes)} | {sum(reference)} | "
              f'{agree_flat}, {agree}/{len(boxes)} | {base * 1e3:.1f} | {slow * 1e3:.1f} | '
              f'{fast * 1e3:.1f} | {ratios} | '
              f'{hierarchy_seconds(geometry, args.repeat) * 1e3:.2f} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
