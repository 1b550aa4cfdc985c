"""The pose evaluation (``grasping.candidates.poses``) against closed forms: boxes and a sphere."""

import dataclasses
import math

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.candidates.poses import evaluate_poses, PoseFlags, PoseOptions
from quadgrasp_core.grasping.rejections import Rejection
from quadgrasp_core.gripper import load_gripper
from quadgrasp_core.mechanics import contact
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.scene import SupportPlane

GRIPPER = load_gripper('robotiq_2f85')
D = GRIPPER.indentation_depth
K = GRIPPER.pad_stiffness
PAD_AREA = GRIPPER.pad_width * GRIPPER.pad_length
# Closing along world x, approaching from above (gripper z = -z), pad width along world y.
DOWN_X = np.column_stack([(0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0)])
# The box of ``shapes.box`` stands on z = 0: 80 mm high. A grasp centre 5 mm below the pad's
# half length from the top keeps the whole pad on the side faces and the palm above the box.
BOX_SIZE = (0.04, 0.06, 0.08)
CENTRE_Z = BOX_SIZE[2] - 0.5 * GRIPPER.pad_length - 0.005
SPHERE_RADIUS = 0.025


def _box(size=BOX_SIZE, *extra):
    """Return a GraspableObject of a box (and further (vertices, faces, offset) blocks)."""
    vertices, faces = shapes.box(size)
    for block, offset in extra:
        more, more_faces = shapes.box(block)
        faces = np.concatenate([faces, more_faces + len(vertices)])
        vertices = np.concatenate([vertices, more + np.asarray(offset)])
    return GraspableObject.from_mesh(vertices, faces)


@pytest.fixture(scope='module')
def box():
    return _box()


@pytest.fixture(scope='module')
def sphere():
    return GraspableObject.from_mesh(*shapes.sphere(radius=SPHERE_RADIUS, subdivisions=4))


def _evaluate(graspable, positions, rotations=DOWN_X, **options):
    positions = np.atleast_2d(np.asarray(positions, dtype=np.float64))
    rotations = np.broadcast_to(rotations, (len(positions), 3, 3))
    flags = options.pop('flags', None)
    return evaluate_poses(graspable, GRIPPER, positions, rotations, flags=flags,
                          options=PoseOptions(**options))


@pytest.mark.parametrize('model', ['mesh', 'analytic'])
def test_box_across_two_parallel_faces(box, model):
    # Started 3 mm off centre along the closing axis: the grasp is re-centred between the faces.
    evaluation = _evaluate(box, (0.003, 0.0, CENTRE_Z), contact_model=model)
    assert evaluation.rejections == (None,) and evaluation.collision == ('',)
    assert evaluation.passed.tolist() == [True]
    closed = evaluation.closed
    assert closed.width[0] == pytest.approx(BOX_SIZE[0], abs=1e-12)
    np.testing.assert_allclose(closed.position[0], (0.0, 0.0, CENTRE_Z), atol=1e-12)
    np.testing.assert_allclose(closed.offset[0], (-0.023, 0.017), atol=1e-12)
    frames = evaluation.frames
    np.testing.assert_allclose(frames.centres[0], [(-0.02, 0.0, CENTRE_Z), (0.02, 0.0, CENTRE_Z)],
                               atol=1e-12)
    np.testing.assert_allclose(frames.normals[0], [(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0)])
    np.testing.assert_allclose(frames.points[0], frames.centres[0], atol=1e-12)
    contacts = evaluation.contacts
    assert contacts.rows.tolist() == [0] and contacts.usable.tolist() == [True]
    # The whole pad on a plane, pressed D: uniform pressure K D over the pad.
    a, b = 0.5 * GRIPPER.pad_width, 0.5 * GRIPPER.pad_length
    e_n = contact.e_n_rectangle_uniform(a, b)
    for patch, centre in zip(contacts.pairs[0], frames.centres[0]):
        assert patch.in_contact
        assert patch.area == pytest.approx(PAD_AREA, rel=1e-9)
        assert patch.normal_force == pytest.approx(K * D * PAD_AREA, rel=1e-9)
        np.testing.assert_allclose(patch.centroid, centre, atol=1e-9)
        # Mesh patches sample the pad at cell centres (24 x 24): e_n within a few parts in 1e3.
        assert patch.e_n == pytest.approx(e_n, rel=1e-9 if model == 'analytic' else 3e-3)
    np.testing.assert_allclose(contacts.e_n[0], [p.e_n for p in contacts.pairs[0]])


def test_box_patches_as_arrays_match_the_patch_objects(box):
    positions = [(0.0, dy, CENTRE_Z) for dy in (-0.02, 0.0, 0.025)]
    objects = _evaluate(box, positions).contacts
    arrays = _evaluate(box, positions, patch_objects=False).contacts
    assert arrays.pairs is None and objects.rows.tolist() == arrays.rows.tolist() == [0, 1, 2]
    np.testing.assert_array_equal(objects.usable, arrays.usable)
    np.testing.assert_allclose(objects.e_n, arrays.e_n, rtol=0.0, atol=0.0)
    np.testing.assert_allclose(objects.centroid, arrays.centroid, rtol=0.0, atol=0.0)
    # 25 mm off centre along the 60 mm face, 6 mm of the 22 mm pad hang over its edge: the
    # patch ends at the edge within one of the 24 cells across the pad.
    overhang = objects.pairs[2][0]
    cell = GRIPPER.pad_width / 24
    assert abs(overhang.area - (0.011 + 0.005) * GRIPPER.pad_length) < cell * GRIPPER.pad_length


def test_half_turn_twins_share_their_patches(box):
    # The same pads approached from the other side (gripper x and z reversed): one computation.
    evaluation = evaluate_poses(box, GRIPPER, [(0.0, 0.0, 0.04)] * 2, [
        np.column_stack([(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]),
        np.column_stack([(0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0)])])
    contacts = evaluation.contacts
    assert contacts.rows.tolist() == [0, 1] and contacts.keys[0] == contacts.keys[1]
    assert all(a is b for a, b in zip(contacts.pairs[0], contacts.pairs[1]))


@pytest.mark.parametrize('model', ['mesh', 'analytic'])
def test_sphere_gripped_through_its_centre(sphere, model):
    evaluation = _evaluate(sphere, (0.0, 0.0, 0.0), contact_model=model)
    assert evaluation.rejections == (None,) and evaluation.passed.tolist() == [True]
    r, closed = SPHERE_RADIUS, evaluation.closed
    # The facets of a 5120-face icosphere lie within 5e-4 R of the sphere.
    assert closed.width[0] == pytest.approx(2.0 * r, rel=1e-3)
    np.testing.assert_allclose(closed.position[0], 0.0, atol=1e-5)
    # Pressed D, the sphere's patch is a disc of radius a = sqrt(2 R D) (inside the pad):
    # area pi 2 R D, Winkler force K D area / 2, e_n = 8 a / 15.
    a = math.sqrt(2.0 * r * D)
    assert a < 0.5 * min(GRIPPER.pad_width, GRIPPER.pad_length)
    for patch in evaluation.contacts.pairs[0]:
        if model == 'analytic':
            assert patch.method == 'analytic' and patch.shape == 'ellipse'
            assert patch.area == pytest.approx(math.pi * 2.0 * r * D, rel=5e-3)
            assert patch.normal_force == pytest.approx(0.5 * K * D * patch.area, rel=1e-9)
            assert patch.e_n == pytest.approx(contact.e_n_ellipse_exact(a, a), rel=5e-3)
        else:
            assert patch.area == pytest.approx(math.pi * 2.0 * r * D, rel=0.05)
            assert patch.normal_force == pytest.approx(0.5 * K * D * patch.area, rel=0.05)
            assert patch.e_n == pytest.approx(contact.e_n_ellipse_exact(a, a), rel=0.05)
    assert contact.e_n_ellipse_exact(a, a) == pytest.approx(8.0 * a / 15.0, rel=1e-12)


def test_pads_beside_the_object_are_off_surface(sphere):
    # 200 mm beside the sphere across the closing axis: no pad ray meets it.
    evaluation = _evaluate(sphere, [(0.0, 0.2, 0.0), (0.0, 0.0, 0.0)])
    assert evaluation.rejections == (Rejection.OFF_SURFACE, None)
    assert math.isnan(evaluation.closed.width[0])
    assert np.all(evaluation.closed.touch_face[0] == -1)
    assert evaluation.contacts.rows.tolist() == [1]
    assert evaluation.passed.tolist() == [False, True]


def test_finger_through_a_block_beside_the_box_collides():
    # A 10 mm block beside the box at x 30-40 mm, above the pads' reach (z 85-95 mm): the +y
    # finger (x from 22 to 57.5 mm, z up to the palm at 100 mm) runs through it, the pads'
    # rays (z 40-75 mm) do not meet it.
    graspable = _box(BOX_SIZE, ((0.01, 0.01, 0.01), (0.035, 0.0, 0.085)))
    evaluation = _evaluate(graspable, (0.0, 0.0, CENTRE_Z))
    assert evaluation.closed.width[0] == pytest.approx(BOX_SIZE[0], abs=1e-12)
    assert evaluation.rejections == (Rejection.COLLISION,)
    assert evaluation.collision == ('finger_+y',)
    assert evaluation.contacts.rows.tolist() == [] and not evaluation.passed.any()


def test_too_wide_box_fails_the_opening_and_the_stroke():
    # 100 mm across: wider than the 85 mm stroke. 80 mm: within it, but not with 2 x 5 mm of
    # pre-grasp clearance (stroke margin), which the samples' options leave out.
    wide = _box((0.1, 0.06, 0.08))
    evaluation = _evaluate(wide, (0.0, 0.0, CENTRE_Z))
    assert evaluation.rejections == (Rejection.OPENING,)
    assert evaluation.closed.width[0] == pytest.approx(0.1, abs=1e-12)
    broad = _box((0.08, 0.06, 0.08))
    assert _evaluate(broad, (0.0, 0.0, CENTRE_Z)).rejections == (Rejection.STROKE,)
    assert _evaluate(broad, (0.0, 0.0, CENTRE_Z), stroke=False).rejections == (None,)


def test_nominal_opening_rejects_before_closing(box):
    flags = dataclasses.replace(PoseFlags.free(2), nominal_opening=np.array([0.1, 0.04]))
    evaluation = _evaluate(box, [(0.0, 0.0, CENTRE_Z)] * 2, flags=flags)
    assert evaluation.pads_closed.tolist() == [False, True]
    assert evaluation.rejections == (Rejection.OPENING, None)
    assert math.isnan(evaluation.closed.width[0])
    assert evaluation.closed.width[1] == pytest.approx(BOX_SIZE[0], abs=1e-12)


def test_pads_must_land_on_the_target_region(box):
    evaluation = _evaluate(box, (0.0, 0.0, CENTRE_Z))
    labels = np.asarray(box.face_labels)
    face = int(evaluation.closed.center_face[0, 0])
    on, off = int(labels[face]), int(labels[face]) + 1
    for target, expected in ((on, None), (off, Rejection.OFF_SURFACE)):
        flags = dataclasses.replace(PoseFlags.free(1), surface_id=np.array([target]),
                                    any_region=np.array([False]),
                                    edge_contact=np.array([False]))
        assert _evaluate(box, (0.0, 0.0, CENTRE_Z), flags=flags).rejections == (expected,)


@pytest.mark.parametrize('standoff', [None, 0.1])
def test_support_plane_too_near_the_fingertips_rejects_the_pose(box, standoff):
    # Approaching from above, the fingertips (gripper z = +pad_length / 2) are the lowest
    # points: at CENTRE_Z - pad_length / 2, the pre-grasp pose higher. A plane z = c rejects
    # the pose once the tips come within support_clearance of it; the pads are not pressed.
    tips = CENTRE_Z - 0.5 * GRIPPER.pad_length
    limit = tips - GRIPPER.support_clearance
    for c, expected in ((limit - 5e-4, None), (limit + 5e-4, Rejection.SUPPORT),
                        (tips + 0.01, Rejection.SUPPORT)):
        plane = SupportPlane.from_coefficients((0.0, 0.0, 1.0, -c))
        evaluation = _evaluate(box, (0.0, 0.0, CENTRE_Z), support=plane, path_standoff=standoff)
        assert evaluation.rejections == (expected,)
        assert len(evaluation.contacts.rows) == (1 if expected is None else 0)
    # A pose a check before it rejects keeps that check's reason.
    wide = _box((0.08, 0.06, 0.08))
    plane = SupportPlane.from_coefficients((0.0, 0.0, 1.0, -(tips + 0.01)))
    assert _evaluate(wide, (0.0, 0.0, CENTRE_Z), support=plane).rejections == (Rejection.STROKE,)


def test_options_are_checked(box):
    with pytest.raises(ParameterError, match='one value per pose'):
        _evaluate(box, [(0.0, 0.0, CENTRE_Z)] * 2, flags=PoseFlags.free(3))
    with pytest.raises(Exception, match='contact_model'):
        PoseOptions(contact_model='fem')
    with pytest.raises(Exception, match='patch_objects'):
        PoseOptions(contact_model='analytic', patch_objects=False)
