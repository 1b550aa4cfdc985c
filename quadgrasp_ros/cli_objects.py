"""
``quadgrasp objects``: the built-in objects and gripper presets, listed without building them.

Building the eleven objects takes seconds (two are boolean unions, the imports alone take
trimesh and scipy), so the listing comes from ``BUILTIN_CATALOGUE``, which
test/test_cli.py checks against ``presentation.shapes.builtin_object``.
"""

from quadgrasp_core.presets import available_grippers

#: Built-in objects in the order of ``presentation.shapes.BUILTIN_OBJECTS``: name, face count,
#: bounding-box size x, y, z in whole millimetres (as ``quadgrasp objects`` prints it).
BUILTIN_CATALOGUE = (
    ('duck', 7522, (104, 66, 82)),
    ('bottle', 5568, (66, 66, 195)),
    ('elliptic_bottle', 4608, (80, 44, 177)),
    ('can', 4032, (66, 66, 115)),
    ('box', 3456, (60, 80, 120)),
    ('mug', 5564, (111, 80, 95)),
    ('sphere', 1280, (80, 80, 80)),
    ('ellipsoid', 1280, (100, 70, 50)),
    ('elliptic_cylinder', 3936, (60, 40, 100)),
    ('capsule', 5184, (40, 40, 120)),
    ('torus', 2784, (104, 104, 24)),
)


def cmd_objects(args):
    """Run ``quadgrasp objects``: list the built-in objects and gripper presets; return 0."""
    print('built-in objects:')
    for name, faces, (x, y, z) in BUILTIN_CATALOGUE:
        print(f'  {name:<18s} {faces:>6d} faces  {x} x {y} x {z} mm')
    print('gripper presets: ' + ', '.join(available_grippers()))
    return 0
