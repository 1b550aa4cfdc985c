"""Tests of pad closing by rays and of the fcl gripper collision checks."""

import fcl
import numpy as np
import pytest
from quadgrasp_core.errors import MeshError, ParameterError
from quadgrasp_core.geometry import box_cull
from quadgrasp_core.geometry.collision import ObjectGeometry, point_in_box
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.gripper import gripper_rotation, load_gripper
from quadgrasp_core.presentation import shapes


@pytest.fixture(scope='module')
def gripper():
    return load_gripper('robotiq_2f85')


def _pose(closing, approach):
    return gripper_rotation(np.asarray(closing, float), np.asarray(approach, float))


def test_close_pads_on_a_box_finds_its_width_and_centre(gripper):
    vertices, faces = shapes.box((0.05, 0.07, 0.1))
    geometry = ObjectGeometry(RayScene(vertices, faces))
    rotation = _pose([1, 0, 0], [0, -1, 0])
    # Nominal centres off the box centre along the closing axis: the pads re-centre the grasp.
    positions = np.array([[0.0, 0.0, 0.05], [0.012, 0.0, 0.04], [-0.02, 0.01, 0.06]])
    out = geometry.close_pads(gripper, positions, np.stack([rotation] * 3))
    np.testing.assert_allclose(out['width'], 0.05, atol=1e-6)
    np.testing.assert_allclose(out['position'][:, 0], 0.0, atol=1e-6)
    np.testing.assert_allclose(out['position'][:, 1:], positions[:, 1:], atol=1e-9)
    np.testing.assert_allclose(out['center_gap'], 0.0, atol=1e-6)
    # The pad centre rays hit the faces x = -0.025 and x = +0.025.
    centres = vertices[faces[out['center_face']]].mean(axis=2)
    np.testing.assert_allclose(centres[:, 0, 0], -0.025, atol=1e-9)
    np.testing.assert_allclose(centres[:, 1, 0], 0.025, atol=1e-9)


def test_close_pads_on_a_sphere_touches_with_the_pad_centre(gripper):
    radius = 0.03
    vertices, faces = shapes.sphere(radius, subdivisions=4)
    geometry = ObjectGeometry(RayScene(vertices, faces))
    rng = np.random.default_rng(3)
    rotations = []
    for _ in range(6):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        rotations.append(_pose(q[:, 0], q[:, 1]))
    out = geometry.close_pads(gripper, np.zeros((6, 3)), np.stack(rotations))
    # An icosphere of level 4 lies within 0.05 % of its radius inside the sphere.
    np.testing.assert_allclose(out['width'], 2 * radius, rtol=2e-3)
    assert np.all(out['center_gap'] < 2e-5)


def test_close_pads_misses_outside_the_object(gripper):
    vertices, faces = shapes.sphere(0.02, subdivisions=2)
    geometry = ObjectGeometry(RayScene(vertices, faces))
    out = geometry.close_pads(gripper, np.array([[0.0, 0.0, 0.2]]), _pose([1, 0, 0], [0, 1, 0]))
    assert np.all(np.isnan(out['offset']))
    assert np.isnan(out['width'][0])
    assert np.all(out['center_face'] == -1)


def test_short_bottle_neck_makes_the_pad_touch_the_shoulder_first(gripper):
    # Closing along x, approach along y: pad width (22 mm) along the bottle axis z.
    rotation = _pose([1, 0, 0], [0, 1, 0])
    for neck_height, short in ((0.010, True), (0.06, False)):
        vertices, faces = shapes.bottle(neck_radius=0.012, neck_height=neck_height,
                                        shoulder_height=0.03)
        geometry = ObjectGeometry(RayScene(vertices, faces))
        neck_middle = 0.13 + 0.03 + 0.5 * neck_height
        out = geometry.close_pads(gripper, np.array([[0.0, 0.0, neck_middle]]), rotation)
        if short:
            # The shoulder, wider than the neck, stops the pad far outside the neck.
            assert out['width'][0] > 2 * 0.012 + 0.004
            assert np.all(out['center_gap'][0] > gripper.indentation_depth)
        else:
            assert out['width'][0] == pytest.approx(2 * 0.012, rel=0.01)
            assert np.all(out['center_gap'][0] < 1e-4)


def test_mug_handle_side_collides_other_side_is_free(gripper):
    vertices, faces = shapes.mug()
    geometry = ObjectGeometry(RayScene(vertices, faces))
    centre = np.array([[0.0, 0.0, 0.095 / 2]])
    # Approach along -x: the palm comes from the handle side (+x).
    from_handle = _pose([0, 1, 0], [-1, 0, 0])
    from_opposite = _pose([0, 1, 0], [1, 0, 0])
    for rotation, expected in ((from_handle, 'palm'), (from_opposite, '')):
        out = geometry.close_pads(gripper, centre, rotation)
        assert out['width'][0] == pytest.approx(0.08, abs=1e-3)
        assert np.all(out['center_gap'][0] < 1e-4)
        part = geometry.collides(gripper, out['position'][0], rotation, out['width'][0],
                                 clearance=gripper.indentation_depth)
        assert part == expected


def test_pads_pressing_a_box_are_not_a_collision_but_a_wider_box_is(gripper):
    vertices, faces = shapes.box((0.05, 0.07, 0.1))
    geometry = ObjectGeometry(RayScene(vertices, faces))
    rotation = _pose([1, 0, 0], [0, -1, 0])
    position = np.array([0.0, 0.0, 0.05])
    clearance = gripper.indentation_depth
    assert geometry.collides(gripper, position, rotation, 0.05, clearance) == ''
    # Fingers placed as if the object were 10 mm thinner: the -y finger cuts into the box.
    assert geometry.collides(gripper, position, rotation, 0.04, clearance) == 'finger_-y'


def _box_meets_sphere_surface(half, centre, rotation, radius):
    """Return +1 when the solid box meets the sphere surface, -1 when not, 0 when too close."""
    local = -centre @ rotation
    nearest = np.linalg.norm(local - np.clip(local, -half, half))
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    farthest = np.max(np.linalg.norm(corners * half - local, axis=1))
    band = 1e-3
    if nearest < radius - band and farthest > radius + band:
        return 1
    if nearest > radius + band or farthest < radius - band:
        return -1
    return 0


def test_fcl_boxes_against_a_closed_form_sphere_reference(gripper):
    radius = 0.03
    vertices, faces = shapes.sphere(radius, subdivisions=4)
    geometry = ObjectGeometry(RayScene(vertices, faces))
    rng = np.random.default_rng(7)
    checked = {1: 0, -1: 0}
    for _ in range(200):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        rotation = _pose(q[:, 0], q[:, 1])
        position = rng.uniform(-0.06, 0.06, size=3)
        width = rng.uniform(0.0, gripper.max_opening)
        for part, half, centre in geometry.gripper_boxes(gripper, position, rotation, width,
                                                         0.0, approach_length=0.01):
            expected = _box_meets_sphere_surface(half, centre, rotation, radius)
            if expected == 0:
                continue
            hit = _fcl_box_hits(geometry, half, centre, rotation)
            assert hit == (expected == 1), (part, position, width)
            checked[expected] += 1
    assert checked[1] > 20 and checked[-1] > 20


def _whole_mesh_object(geometry):
    """Return the fcl collision object of the whole mesh of ``geometry`` (built once, here)."""
    cached = getattr(geometry, '_test_fcl_object', None)
    if cached is None:
        bvh = fcl.BVHModel()
        bvh.beginModel(len(geometry.vertices), len(geometry.faces))
        bvh.addSubModel(np.asarray(geometry.vertices, dtype=np.float64),
                        np.asarray(geometry.faces, dtype=np.int32))
        bvh.endModel()
        cached = (bvh, fcl.CollisionObject(bvh, fcl.Transform()))
        geometry._test_fcl_object = cached
    return cached[1]


def _fcl_box_hits(geometry, half, centre, rotation):
    """Return whether python-fcl finds the box meeting the BVH of the whole mesh."""
    box = fcl.CollisionObject(fcl.Box(*(2 * half)), fcl.Transform(rotation, centre))
    return fcl.collide(box, _whole_mesh_object(geometry), fcl.CollisionRequest(),
                       fcl.CollisionResult()) > 0


def test_gripper_boxes_follow_the_documented_geometry(gripper):
    vertices, faces = shapes.sphere(0.02, subdivisions=1)
    geometry = ObjectGeometry(RayScene(vertices, faces))
    rotation = _pose([0, 0, 1], [1, 0, 0])
    position = np.array([0.1, 0.2, 0.3])
    width = 0.04
    boxes = {part: (half, centre) for part, half, centre in geometry.gripper_boxes(
        gripper, position, rotation, width, 0.002, approach_length=0.1)}
    assert set(boxes) == {'finger_-y', 'finger_+y', 'palm'}
    # A point just outside the -y pad face (gripper y = -w/2 - 3 mm, z = 0) is in the finger,
    # one 1 mm outside the face (inside the clearance) is not, nor is the grasp centre.
    for y, inside in ((-0.023, True), (-0.021, False), (0.0, False)):
        point = position + rotation @ np.array([0.0, y, 0.0])
        assert point_in_box(point[None], *boxes['finger_-y'], rotation)[0] == inside
    # The palm face lies at z = pad_length / 2 - finger_depth.
    palm_z = gripper.pad_length / 2 - gripper.finger_depth
    for z, inside in ((palm_z - 0.001, True), (palm_z + 0.001, False), (palm_z - 0.1, True)):
        point = position + rotation @ np.array([0.0, 0.0, z])
        assert point_in_box(point[None], *boxes['palm'], rotation)[0] == inside


def test_bad_meshes_raise_mesh_errors():
    with pytest.raises(MeshError, match='shape'):
        RayScene(np.zeros((3, 2)), np.array([[0, 1, 1]]))
    with pytest.raises(MeshError, match='finite'):
        RayScene(np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]]), np.array([[0, 1, 2]]))
    with pytest.raises(MeshError, match='indices'):
        RayScene(np.eye(3), np.array([[0, 1, 3]]))
    with pytest.raises(MeshError, match='integer'):
        RayScene(np.eye(3), np.array([[0.0, 1.0, 2.0]]))
    # The geometry takes a ray scene, not mesh arrays.
    with pytest.raises(ParameterError, match='RayScene'):
        ObjectGeometry((np.eye(3), np.array([[0, 1, 2]])))


@pytest.mark.parametrize('shape', ['box', 'sphere', 'mug'])
def test_culled_box_queries_agree_with_fcl_on_the_whole_mesh(shape):
    # Reference: python-fcl against the BVH of the whole mesh. The large faces of a box are
    # crossed by small boxes without a vertex inside (the straddling case the cull leaves
    # to fcl); the sphere and the mug have vertices inside most hitting boxes.
    vertices, faces = {'box': lambda: shapes.box((0.05, 0.07, 0.1)),
                       'sphere': lambda: shapes.sphere(0.03, subdivisions=3),
                       'mug': shapes.mug}[shape]()
    geometry = ObjectGeometry(RayScene(vertices, faces))
    rng = np.random.default_rng(17)
    low, high = geometry.bounds
    outcomes = {True: 0, False: 0}
    for _ in range(300):
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))
        q[:, 2] *= np.linalg.det(q)  # a rotation (fcl reads the matrix as a quaternion)
        half = rng.uniform(0.001, 0.02, size=3)
        centre = rng.uniform(low - 0.01, high + 0.01)
        expected = _fcl_box_hits(geometry, half, centre, q)
        assert geometry.box_collides(half, centre, q) == expected, (half, centre)
        outcomes[expected] += 1
    assert outcomes[True] > 30 and outcomes[False] > 30


def test_a_vertex_of_no_face_is_no_collision():
    vertices, faces = shapes.box((0.05, 0.07, 0.1))
    stray = np.vstack([vertices, [[0.3, 0.0, 0.0]]])
    geometry = ObjectGeometry(RayScene(stray, faces))
    assert not geometry.box_collides(np.full(3, 0.01), np.array([0.3, 0.0, 0.0]), np.eye(3))
    assert geometry.box_collides(np.full(3, 0.01), np.array([0.025, 0.0, 0.05]), np.eye(3))


def _random_rotation(rng):
    """Return a uniformly random rotation matrix (det +1; fcl reads it as a quaternion)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    q[:, 2] *= np.linalg.det(q)
    return q


def _tangent_rotation(rng, normal, axis):
    """Return a random rotation whose column ``axis`` is the unit vector ``normal``."""
    q = _random_rotation(rng)
    q[:, axis] = normal
    others = [k for k in range(3) if k != axis]
    first = q[:, others[0]] - normal * (normal @ q[:, others[0]])
    q[:, others[0]] = first / np.linalg.norm(first)
    q[:, others[1]] = np.cross(normal, q[:, others[0]])
    if np.linalg.det(q) < 0.0:
        q[:, others[1]] *= -1.0
    return q


def _cull_test_boxes(geometry, rng):
    """
    Return seeded test boxes ``(kind, half, centre, rotation)`` around the mesh of ``geometry``.

    Kinds: 'random' (log-uniform half extents from 1/1000 to 1/2 of the diagonal on each axis,
    so that thin plates, needles and the planner's long palm corridors all occur), 'whole' (the
    whole mesh inside), 'far', 'near' (a face plane of the box 1e-4 diagonals in front of or
    behind a mesh vertex, along the normal of one of its faces) and 'tangent' (exactly
    through the vertex, up to rounding); 'odd' boxes (zero, negative or infinite half extents,
    sheared axes, NaN, overflowing products) are only for the cull.
    """
    vertices, faces = geometry.vertices, geometry.faces
    low, high = geometry.bounds
    diagonal = geometry.diagonal
    boxes = []
    for _ in range(1200):
        half = diagonal * np.exp(rng.uniform(np.log(1e-3), np.log(0.5), size=3))
        centre = rng.uniform(low - 0.2 * diagonal, high + 0.2 * diagonal)
        boxes.append(('random', half, centre, _random_rotation(rng)))
    for _ in range(100):
        half = diagonal * rng.uniform(1.0, 2.0, size=3)
        centre = geometry.center + rng.uniform(-0.1, 0.1, size=3) * diagonal
        boxes.append(('whole', half, centre, _random_rotation(rng)))
    for _ in range(100):
        direction = rng.normal(size=3)
        centre = geometry.center + direction / np.linalg.norm(direction) * rng.uniform(3, 10) * (
            diagonal)
        half = diagonal * rng.uniform(0.01, 0.5, size=3)
        boxes.append(('far', half, centre, _random_rotation(rng)))
    corners = vertices[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    for kind, count in (('near', 300), ('tangent', 300)):
        for _ in range(count):
            face = rng.integers(len(faces))
            point = corners[face, rng.integers(3)]
            axis = rng.integers(3)
            rotation = _tangent_rotation(rng, normals[face], axis)
            half = diagonal * np.exp(rng.uniform(np.log(1e-3), np.log(0.3), size=3))
            gap = 0.0 if kind == 'tangent' else rng.choice([-1e-4, 1e-4]) * diagonal
            # The box's face plane at +half along the face normal passes through the vertex
            # (gap 0), or just behind it (gap < 0: the vertex is inside) or in front of it.
            centre = point + normals[face] * (half[axis] + gap)
            boxes.append((kind, half, centre, rotation))
    for _ in range(100):
        half = diagonal * rng.uniform(-0.05, 0.2, size=3)
        half[rng.integers(3)] = rng.choice([0.0, -0.01 * diagonal, 0.3 * diagonal])
        rotation = _random_rotation(rng) * rng.uniform(0.5, 2.0, size=3)
        centre = vertices[rng.integers(len(vertices))].copy()
        if rng.uniform() < 0.1:
            centre[rng.integers(3)] = np.nan
        boxes.append(('odd', half, centre, rotation))
        # A box of no extent on the vertex itself: that vertex alone is in the closed box.
        boxes.append(('odd', np.zeros(3), vertices[rng.integers(len(vertices))].copy(),
                      _random_rotation(rng)))
    # Infinite half extents, and coordinates or axes where the products overflow.
    for half, centre, scale in ((np.full(3, np.inf), geometry.center, 1.0),
                                ([np.inf, 0.01, np.inf], geometry.center, 1.0),
                                ([1e300, 1e300, 1e300], [1e300, 0.0, 0.0], 1.0),
                                ([0.01, 0.02, 0.03], geometry.center, 1e300),
                                ([1e300, 1e300, 1e300], geometry.center, 1e10)):
        boxes.append(('odd', np.asarray(half, dtype=np.float64),
                      np.asarray(centre, dtype=np.float64), _random_rotation(rng) * scale))
    return boxes


_CULL_MESHES = {
    # 20480 faces: 640 chunks in 40 groups, a scan's size.
    'sphere': lambda: shapes.sphere(0.04, subdivisions=5),
    'torus': lambda: shapes.torus(0.05, 0.015),
    # Large flat faces on axis-aligned planes: straddling boxes without a vertex inside.
    'box': lambda: shapes.box((0.05, 0.07, 0.1), resolution=3),
    # A thin plate: both of its faces in most chunks' bounds.
    'plate': lambda: shapes.box((0.1, 0.08, 0.001), resolution=40),
    # Far from the origin: the round-off margin grows with the coordinates.
    'offset_torus': lambda: (shapes.torus(0.05, 0.015)[0] + [12.0, -7.0, 3.0],
                             shapes.torus(0.05, 0.015)[1]),
}


@pytest.mark.parametrize('shape', sorted(_CULL_MESHES))
def test_hierarchical_cull_is_the_brute_force_cull_and_agrees_with_fcl(shape):
    # (a) The cull walking the chunk hierarchy gives exactly the brute-force cull's answer,
    # the very vertex-in-box flag and set of near faces (so fcl builds the same BVH), on every
    # box, tangent and odd ones included. (b) box_collides agrees with python-fcl against the
    # BVH of the whole mesh on every well-posed box with a clear answer.
    vertices, faces = _CULL_MESHES[shape]()
    geometry = ObjectGeometry(RayScene(vertices, faces))
    rng = np.random.default_rng(29)
    outcomes = {'inside': 0, 'near hit': 0, 'near miss': 0, 'culled': 0}
    for kind, half, centre, rotation in _cull_test_boxes(geometry, rng):
        inside, near = box_cull.box_cull(geometry._cull_vertices, *geometry._cull_tree,
                                         centre, rotation, half)
        expected_inside, expected_near = box_cull.box_cull_reference(
            geometry._cull_vertices, geometry._cull_faces, centre, rotation, half)
        assert inside == expected_inside, (kind, half, centre, rotation)
        if not inside:
            np.testing.assert_array_equal(near, expected_near, err_msg=kind)
        if kind == 'odd':
            continue
        hit = geometry.box_collides(half, centre, rotation)
        # The design before the hierarchy: the brute-force cull, then fcl on its near faces.
        assert hit == geometry._culled_answer((expected_inside, expected_near), half, centre,
                                              rotation)
        if kind != 'tangent':
            # (Exactly tangent, a vertex on the box's surface is in the closed box, a contact
            # that fcl may not report: the culled design answers True, as it did before.)
            assert hit == _fcl_box_hits(geometry, half, centre, rotation), (kind, half, centre)
        if kind == 'whole':
            assert inside
        elif kind == 'far':
            assert not hit and len(near) == 0
        outcomes['inside' if inside else 'culled' if len(near) == 0
                 else 'near hit' if hit else 'near miss'] += 1
    # Every branch of the cull and of box_collides was taken often.
    assert outcomes['inside'] >= 200 and outcomes['culled'] >= 200, outcomes
    assert outcomes['near hit'] >= 20 and outcomes['near miss'] >= 5, outcomes


def test_cull_hierarchy_bounds_hold_their_faces():
    vertices, faces = shapes.torus(0.05, 0.015)
    geometry = ObjectGeometry(RayScene(vertices, faces))
    sorted_faces, order, chunks, groups, margin, roundoff, floor = geometry._cull_tree
    cull_vertices, cull_faces = geometry._cull_vertices, geometry._cull_faces
    np.testing.assert_array_equal(np.sort(order), np.arange(len(cull_faces)))
    np.testing.assert_array_equal(sorted_faces, cull_faces[order])
    size = box_cull.CULL_CHUNK_FACES
    assert len(chunks) == -(-len(faces) // size)
    assert len(groups) == -(-len(chunks) // box_cull.CULL_GROUP_CHUNKS)
    slack = 1e-15
    for c, (middle, half) in enumerate(chunks):
        points = cull_vertices[sorted_faces[c * size:(c + 1) * size].ravel()]
        assert np.all(np.abs(points - middle) <= half + slack)
        # Tight: the bounds are those of the chunk's vertices.
        np.testing.assert_allclose(points.max(axis=0) - points.min(axis=0), 2 * half,
                                   atol=slack)
        group = groups[c // box_cull.CULL_GROUP_CHUNKS]
        assert np.all(np.abs(points - group[0]) <= group[1] + slack)
    # Morton order makes compact chunks: the median bounds' diagonal is within 3 times the
    # side of a square of the chunk's share of the area (2.2 here; 9.5 for chunks of randomly
    # ordered faces).
    share = np.sqrt(4 * np.pi ** 2 * 0.05 * 0.015 * size / len(faces))
    assert np.median(np.linalg.norm(2 * chunks[:, 1], axis=1)) < 3 * share
    assert margin == pytest.approx(roundoff * np.abs(cull_vertices).max())
    assert roundoff > 0.0 and floor > 0.0


def test_batched_gripper_collisions_are_the_one_pose_answers(gripper):
    # Random grasps around a mug (handle: palm and finger hits, misses), widths from closed to
    # beyond the stroke (no finger boxes): the batched boxes are the one-pose boxes bit for bit,
    # and ``collisions`` answers, for every grasp, what ``box_collides`` on its boxes in turn
    # (the one-box cull, then fcl) answers; ``near_submesh`` is np.unique's compaction.
    vertices, faces = shapes.mug()
    geometry = ObjectGeometry(RayScene(vertices, faces))
    rng = np.random.default_rng(41)
    n = 300
    positions = geometry.center + rng.uniform(-0.08, 0.08, size=(n, 3))
    rotations = np.stack([_pose(*np.linalg.qr(rng.normal(size=(3, 3)))[0][:, :2].T)
                          for _ in range(n)])
    widths = rng.uniform(0.0, gripper.max_opening + 3.0 * gripper.finger_thickness, size=n)
    clearance, length = gripper.indentation_depth, 0.12
    halves, centres, fingers = geometry.gripper_box_arrays(gripper, positions, rotations,
                                                           widths, clearance, length)
    assert 0 < fingers.sum() < n
    expected = []
    for i in range(n):
        boxes = geometry.gripper_boxes(gripper, positions[i], rotations[i], float(widths[i]),
                                       clearance, length)
        parts = [part for part, _, _ in boxes]
        assert parts == (['finger_-y', 'finger_+y', 'palm'] if fingers[i] else ['palm'])
        for k, (_, half, centre) in enumerate(boxes, start=3 - len(boxes)):
            np.testing.assert_array_equal(halves[i, k], half)
            np.testing.assert_array_equal(centres[i, k], centre)
        expected.append(next((part for part, half, centre in boxes
                              if geometry.box_collides(half, centre, rotations[i])), ''))
    found = geometry.collisions(gripper, positions, rotations, widths, clearance, length)
    assert found == expected
    assert {'', 'palm', 'finger_-y', 'finger_+y'} <= set(found)
    near = np.sort(rng.choice(len(geometry._cull_faces), size=40, replace=False))
    used, local = box_cull.near_submesh(geometry._cull_faces, near)
    expected_used, inverse = np.unique(geometry._cull_faces[near], return_inverse=True)
    np.testing.assert_array_equal(used, expected_used)
    np.testing.assert_array_equal(local, inverse.reshape(-1, 3))
