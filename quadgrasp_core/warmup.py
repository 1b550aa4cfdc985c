"""
Compile the numba kernels once, so that a first plan reports its real time.

The decomposition, collision, contact-patch and holding kernels are compiled with
``cache=True``: the machine code is kept in ``__pycache__`` beside the sources and reused by
every later process, but the first process on a machine spends 15-20 s compiling (19 s on the
2-core x86_64 machines, 8 s of it the patch integration and the holding closed form).
``scripts/setup.sh`` runs this module after the install (``python -m quadgrasp_core.warmup``),
so the first ``quadgrasp demo`` on a fresh clone does not.

``freeze_heap`` is the other half of a process's start-up: a full garbage collection walks every
object the collector tracks, and after the imports (numpy, scipy, trimesh, numba, rclpy) that
is 120-170 thousand objects, 25-90 ms with the interpreter lock held, in whichever thread
allocates at the time: a pause of every plan in flight that no deadline check can shorten.
Frozen (``gc.freeze``), the objects of start-up are no longer walked, and a full collection
costs only what was allocated since.
"""

import gc
import sys
import time

from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.gripper import DEFAULT_GRIPPER, load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.scene import lowest_support_plane, Scene


def compile_kernels():
    """
    Plan on small built-in shapes, which runs every numba kernel; return the seconds.

    Each free and on a table (its lowest support plane): the table postures' kernels run only
    with a support plane. The capsule also free with ``contact_depth = 'force'`` (the kernel
    that solves each pad's depth).
    """
    start = time.perf_counter()
    for name in ('box', 'capsule'):
        vertices, faces = shapes.builtin_object(name)
        graspable = GraspableObject.from_mesh(vertices, faces)
        for support in (None, lowest_support_plane(vertices)):
            plan_grasps(Scene.of(graspable, support), load_gripper(DEFAULT_GRIPPER))
    plan_grasps(graspable, load_gripper(DEFAULT_GRIPPER), PlanParams(contact_depth='force'))
    return time.perf_counter() - start


def freeze_heap():
    """
    Collect garbage, then exclude every object alive now from later collections.

    Call it once at the end of a process's start-up (imports, warm-up), before serving; the
    objects of start-up live as long as the process anyway. Returns the number of objects
    frozen.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def main():
    """Compile the kernels and print how long it took."""
    seconds = compile_kernels()
    print(f'numba kernels ready ({seconds:.1f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
