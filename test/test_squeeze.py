"""The squeeze check on the true mesh against the closed form of a tapered block."""

import math

import numpy as np
import pytest
from quadgrasp_core.geometry.collision import ObjectGeometry
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.grasping.candidates.poses import evaluate_poses, PoseOptions
from quadgrasp_core.grasping.candidates.squeeze import friction_cosine, squeeze_line_cosines
from quadgrasp_core.grasping.candidates.squeeze import squeeze_rejection
from quadgrasp_core.grasping.rejections import Rejection
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.objects import GraspableObject
import trimesh

HAND = load_gripper('robotiq_2f85').with_overrides(friction_coefficient=0.5, grip_force=10.0)
# Gripper frame = mesh frame: x along the pad width, y closing, z approach.
POSE = np.eye(3)


def _tapered_block(taper, half_length=0.015):
    """
    Return (vertices, faces) of a block whose two sides y = +-h(x) taper by ``taper`` radians.

    ``h(x) = 25 mm - (x + L) tan(taper)`` for x in [-L, L] (``half_length``, default 15 mm),
    20 mm along z: widest at x = -L, beyond the pad's edge at x = -11 mm, so each pad first
    touches at its edge on a side whose normal lies ``taper`` from the closing axis, and the
    pressed strips are mirror images (their line runs along y): the squeeze holds exactly when
    taper <= atan(mu).
    """
    points = []
    for x in (-half_length, half_length):
        half = 0.025 - (x + half_length) * math.tan(taper)
        for y in (-half, half):
            for z in (-0.01, 0.01):
                points.append((x, y, z))
    hull = trimesh.convex.convex_hull(np.array(points))
    return np.asarray(hull.vertices, dtype=np.float64), np.asarray(hull.faces, dtype=np.int64)


def _rejection(taper):
    vertices, faces = _tapered_block(taper)
    scene = RayScene(vertices, faces)
    closed = ObjectGeometry(scene).close_pads(HAND, np.zeros((1, 3)), POSE[None])
    line = squeeze_line_cosines(scene, HAND, closed['position'][0], POSE,
                                float(closed['width'][0]))
    return squeeze_rejection(scene, HAND, closed['position'][0], POSE,
                             float(closed['width'][0]), closed['touch_face'][0]), line


@pytest.mark.parametrize('degrees', [10.0, 20.0, 25.0, 28.0, 35.0])
def test_a_tapered_block_squeezes_out_beyond_the_friction_angle(degrees):
    # Closed form: both resultants lie along the side normals, `taper` from the closing axis,
    # and the line between them runs along y: cos = cos(taper); the friction angle of mu = 0.5
    # is atan(0.5) = 26.57 degrees.
    taper = math.radians(degrees)
    rejection, line = _rejection(taper)
    assert line == pytest.approx([math.cos(taper)] * 2, abs=1e-9)
    expected = None if taper <= math.atan(HAND.friction_coefficient) else Rejection.QUALITY
    assert rejection is expected
    assert (line >= friction_cosine(HAND)).all() == (expected is None)


def test_the_pose_check_rejects_the_squeeze_only_when_asked():
    vertices, faces = _tapered_block(math.radians(35.0))
    graspable = GraspableObject.from_mesh(vertices, faces)
    position = np.array([[0.0, 0.0, 0.0]])
    rejections = [evaluate_poses(graspable, HAND, position, POSE[None],
                                 options=PoseOptions(squeeze=squeeze)).rejections[0]
                  for squeeze in (False, True)]
    assert rejections == [None, Rejection.QUALITY]
