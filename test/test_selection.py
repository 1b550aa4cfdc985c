"""Tests of the distinct-grasp selection: half-turn twins and non-maximum suppression."""

import math

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.selection import distinct
from scipy.spatial.transform import Rotation

HALF_TURN = np.diag([-1.0, -1.0, 1.0])


def _rot(axis, degrees):
    return Rotation.from_euler(axis, degrees, degrees=True).as_matrix()


def _angle(a, b):
    """Rotation angle of a^T b, radians (scipy: independent of the module's chord formula)."""
    return Rotation.from_matrix(a.T @ b).magnitude()


def _reference_nms(positions, rotations, min_distance, min_angle, symmetric):
    kept = []
    for i in range(len(positions)):
        suppressed = False
        for k in kept:
            angle = _angle(rotations[k], rotations[i])
            if symmetric:
                angle = min(angle, _angle(rotations[k], rotations[i] @ HALF_TURN))
            if (np.linalg.norm(positions[i] - positions[k]) <= min_distance
                    and angle <= min_angle):
                suppressed = True
                break
        if not suppressed:
            kept.append(i)
    return kept


def _reference_twins(positions, rotations, widths, position_tolerance, angle_tolerance,
                     width_tolerance):
    kept = []
    for i in range(len(positions)):
        twin = any(
            np.linalg.norm(positions[i] - positions[k]) <= position_tolerance
            and _angle(rotations[k] @ HALF_TURN, rotations[i]) <= angle_tolerance
            and (widths is None or abs(widths[i] - widths[k]) <= width_tolerance)
            for k in kept)
        if not twin:
            kept.append(i)
    return kept


def _clustered_grasps(seed, bases=15, copies=4, position_jitter=0.002, angle_jitter=6.0):
    """Grasps around a few base grasps: jittered copies, some half-turned, shuffled."""
    rng = np.random.default_rng(seed)
    base_positions = rng.uniform(-0.02, 0.02, size=(bases, 3))
    base_rotations = Rotation.random(bases, random_state=seed).as_matrix()
    base_widths = rng.uniform(0.01, 0.08, bases)
    positions, rotations, widths = [], [], []
    for b in range(bases):
        for _ in range(copies):
            jitter = Rotation.from_rotvec(
                rng.normal(size=3) * math.radians(angle_jitter)).as_matrix()
            turn = HALF_TURN if rng.random() < 0.5 else np.eye(3)
            positions.append(base_positions[b] + rng.normal(size=3) * position_jitter)
            rotations.append(base_rotations[b] @ turn @ jitter)
            widths.append(base_widths[b] + rng.normal() * 0.0015)
    order = rng.permutation(len(positions))
    return (np.array(positions)[order], np.array(rotations)[order], np.array(widths)[order])


# ---- orientation distance ----------------------------------------------------------------

def test_orientation_distances_match_scipy():
    a = Rotation.random(50, random_state=1).as_matrix()
    small = Rotation.from_rotvec(np.random.default_rng(1).normal(size=(50, 3)) * 1e-7)
    b = np.concatenate([Rotation.random(50, random_state=2).as_matrix(),
                        a @ small.as_matrix()])
    a = np.concatenate([a, a])
    expected = [_angle(x, y) for x, y in zip(a, b)]
    np.testing.assert_allclose(distinct.orientation_distances(a, b), expected, atol=1e-9)
    # Small angles keep their relative accuracy (chord formula, not arccos of the trace).
    np.testing.assert_allclose(distinct.orientation_distances(a[50:], b[50:]),
                               small.magnitude(), rtol=1e-6)
    symmetric = distinct.orientation_distances(a, b, symmetric=True)
    expected = [min(_angle(x, y), _angle(x, y @ HALF_TURN)) for x, y in zip(a, b)]
    np.testing.assert_allclose(symmetric, expected, atol=1e-9)
    assert symmetric.max() <= math.pi
    # Turned half a turn about x: pi from both R and R H.
    np.testing.assert_allclose(distinct.orientation_distances(
        np.eye(3)[None], _rot('x', 180)[None], symmetric=True), [math.pi], atol=1e-7)


def test_orientation_distance_of_known_rotations():
    a = np.stack([np.eye(3)] * 4)
    b = np.stack([_rot('z', 30), _rot('x', 90), HALF_TURN, _rot('z', 170)])
    np.testing.assert_allclose(distinct.orientation_distances(a, b),
                               np.radians([30, 90, 180, 170]), atol=1e-12)
    np.testing.assert_allclose(distinct.orientation_distances(a, b, symmetric=True),
                               np.radians([30, 90, 0, 10]), atol=1e-7)


# ---- half-turn twins ---------------------------------------------------------------------

def _twin_set():
    r0 = _rot('xyz', [20, -35, 60])
    p0 = np.array([0.01, 0.02, 0.03])
    grasps = [
        (p0, r0, 0.04),                                                   # 0 A
        (p0 + [0.05, 0.0, 0.0], _rot('y', 40), 0.03),                     # 1 unrelated
        (p0 + [0.001, 0.0, 0.0], r0 @ HALF_TURN @ _rot('x', 2), 0.041),   # 2 twin of A
        (p0 + [0.0, 0.005, 0.0], r0 @ HALF_TURN, 0.04),                   # 3 too far
        (p0, r0 @ HALF_TURN @ _rot('x', 10), 0.04),                       # 4 turned too much
        (p0, r0 @ HALF_TURN, 0.045),                                      # 5 other width
        (p0 + [0.0, 0.0, 0.0005], r0, 0.04),                              # 6 A again, no twin
    ]
    positions, rotations, widths = (np.array(v) for v in zip(*grasps))
    return positions, rotations, widths


def test_half_turn_twins_of_an_explicit_set():
    positions, rotations, widths = _twin_set()
    kept = distinct.half_turn_twins(positions, rotations, widths)
    assert kept.dtype == np.int64
    assert kept.tolist() == [0, 1, 3, 4, 5, 6]
    # Without widths the twin of another width is a twin too.
    assert distinct.half_turn_twins(positions, rotations).tolist() == [0, 1, 3, 4, 6]
    # Wider tolerances take the near twins in as well.
    assert distinct.half_turn_twins(positions, rotations, widths, position_tolerance=0.006,
                                    angle_tolerance=math.radians(11),
                                    width_tolerance=0.006).tolist() == [0, 1, 6]


def test_half_turn_twins_keep_the_better_ranked_one():
    positions, rotations, widths = _twin_set()
    order = [2, 0]  # the twin ranked first stays
    assert distinct.half_turn_twins(positions[order], rotations[order],
                                    widths[order]).tolist() == [0]
    # A twin of a dropped twin is compared with the kept grasps only: 6 repeats A (kept).
    order = [0, 2, 6]
    assert distinct.half_turn_twins(positions[order], rotations[order],
                                    widths[order]).tolist() == [0, 2]


def test_half_turn_twins_match_a_loop_reference():
    positions, rotations, widths = _clustered_grasps(seed=3, position_jitter=0.0007,
                                                     angle_jitter=2.0)
    for kwargs in ({}, {'position_tolerance': 0.004, 'angle_tolerance': math.radians(8)},
                   {'width_tolerance': 0.001}):
        args = {'position_tolerance': distinct.DEFAULT_TWIN_POSITION_TOLERANCE,
                'angle_tolerance': distinct.DEFAULT_TWIN_ANGLE_TOLERANCE,
                'width_tolerance': distinct.DEFAULT_TWIN_WIDTH_TOLERANCE, **kwargs}
        expected = _reference_twins(positions, rotations, widths, **args)
        got = distinct.half_turn_twins(positions, rotations, widths, **kwargs)
        assert got.tolist() == expected
        assert 0 < len(expected) < len(positions)  # the set exercises both outcomes
        # Deterministic.
        assert distinct.half_turn_twins(positions, rotations, widths, **kwargs).tolist() == \
            expected


# ---- non-maximum suppression -------------------------------------------------------------

def test_nms_of_a_hand_made_set():
    positions = np.array([[0.0, 0, 0], [0.005, 0, 0], [0.02, 0, 0], [0.024, 0, 0],
                          [0.003, 0, 0], [0.002, 0, 0]])
    rotations = np.stack([np.eye(3), np.eye(3), np.eye(3), np.eye(3), _rot('z', 30),
                          HALF_TURN])
    # 1 is near 0, 3 near 2; 4 is near 0 but turned 30 deg; 5 is 0 turned half a turn.
    kept = distinct.non_maximum_suppression(positions, rotations)
    assert kept.dtype == np.int64
    assert kept.tolist() == [0, 2, 4]
    assert distinct.non_maximum_suppression(positions, rotations,
                                            symmetric=False).tolist() == [0, 2, 4, 5]
    # A 31 deg angle threshold takes 4 in as well; a 2 mm distance keeps 1 and 3.
    assert distinct.non_maximum_suppression(positions, rotations,
                                            min_angle=math.radians(31)).tolist() == [0, 2]
    assert distinct.non_maximum_suppression(positions, rotations,
                                            min_distance=0.002).tolist() == [0, 1, 2, 3, 4]


def test_nms_is_greedy_a_suppressed_grasp_suppresses_nothing():
    positions = np.array([[0.0, 0, 0], [0.008, 0, 0], [0.016, 0, 0]])
    rotations = np.stack([np.eye(3)] * 3)
    assert distinct.non_maximum_suppression(positions, rotations).tolist() == [0, 2]
    # The order decides: with the middle one ranked first, it suppresses both others.
    order = [1, 0, 2]
    assert distinct.non_maximum_suppression(positions[order],
                                            rotations[order]).tolist() == [0]


def test_nms_thresholds_are_inclusive():
    positions = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.0, 0.0]])
    rotations = np.stack([np.eye(3), np.eye(3), _rot('x', 15)])
    assert distinct.non_maximum_suppression(positions, rotations).tolist() == [0]
    # Zero thresholds suppress exact repeats only.
    positions = np.array([[0.3, -0.2, 0.1], [0.3, -0.2, 0.1], [0.3, -0.2, 0.1 + 1e-6]])
    rotations = np.stack([_rot('y', 20)] * 3)
    assert distinct.non_maximum_suppression(positions, rotations, 0.0, 0.0).tolist() == [0, 2]
    # Infinite distance and a half-turn angle: one grasp per orientation class / everything.
    assert distinct.non_maximum_suppression(positions, rotations, math.inf,
                                            math.pi).tolist() == [0]


@pytest.mark.parametrize('symmetric', [True, False])
def test_nms_matches_a_loop_reference(symmetric):
    positions, rotations, _ = _clustered_grasps(seed=11)
    for min_distance, min_angle in ((0.01, math.radians(15)), (0.006, math.radians(10)),
                                    (0.03, math.radians(40))):
        expected = _reference_nms(positions, rotations, min_distance, min_angle, symmetric)
        got = distinct.non_maximum_suppression(positions, rotations, min_distance, min_angle,
                                               symmetric)
        assert got.tolist() == expected
        assert 0 < len(expected) < len(positions)


def test_block_boundaries_do_not_change_the_result(monkeypatch):
    positions, rotations, _ = _clustered_grasps(seed=4, bases=20, copies=5)
    twin_set = _clustered_grasps(seed=6, bases=20, copies=5, position_jitter=0.0007,
                                 angle_jitter=2.0)
    nms = distinct.non_maximum_suppression(positions, rotations).tolist()
    twins = distinct.half_turn_twins(*twin_set).tolist()
    assert nms == _reference_nms(positions, rotations, distinct.DEFAULT_NMS_DISTANCE,
                                 distinct.DEFAULT_NMS_ANGLE, True)
    assert twins == _reference_twins(*twin_set, distinct.DEFAULT_TWIN_POSITION_TOLERANCE,
                                     distinct.DEFAULT_TWIN_ANGLE_TOLERANCE,
                                     distinct.DEFAULT_TWIN_WIDTH_TOLERANCE)
    assert len(nms) < 100 and len(twins) < 100
    for block in (1, 3, 7, 64):
        monkeypatch.setattr(distinct, '_BLOCK', block)
        assert distinct.non_maximum_suppression(positions, rotations).tolist() == nms
        assert distinct.half_turn_twins(*twin_set).tolist() == twins


def test_many_grasps_beyond_one_block():
    # 600 grasps (more than one block of 256 rows), in a 4 cm cube.
    rng = np.random.default_rng(8)
    positions = rng.uniform(-0.02, 0.02, size=(600, 3))
    rotations = Rotation.random(600, random_state=8).as_matrix()
    got = distinct.non_maximum_suppression(positions, rotations, 0.01, math.radians(60))
    # Reference: loop over grasps, vectorised over the kept ones with scipy.
    kept = []
    for i in range(600):
        if kept:
            close = np.linalg.norm(positions[kept] - positions[i], axis=1) <= 0.01
            relative = np.transpose(rotations[kept], (0, 2, 1)) @ rotations[i]
            angle = np.minimum(Rotation.from_matrix(relative).magnitude(),
                               Rotation.from_matrix(relative @ HALF_TURN).magnitude())
            if np.any(close & (angle <= math.radians(60))):
                continue
        kept.append(i)
    assert got.tolist() == kept
    assert 100 < len(kept) < 600 and kept[-1] > 256


# ---- bad input ---------------------------------------------------------------------------

def test_empty_input():
    empty = (np.zeros((0, 3)), np.zeros((0, 3, 3)))
    assert distinct.non_maximum_suppression(*empty).tolist() == []
    assert distinct.half_turn_twins(*empty, np.zeros(0)).tolist() == []


@pytest.mark.parametrize('kwargs, match', [
    ({'min_distance': -0.01}, 'min_distance'),
    ({'min_distance': math.nan}, 'min_distance'),
    ({'min_angle': -0.1}, 'min_angle'),
    ({'min_angle': 4.0}, 'min_angle'),
    ({'min_angle': (0.1, 0.2)}, 'min_angle'),
])
def test_nms_rejects_bad_thresholds(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        distinct.non_maximum_suppression(np.zeros((2, 3)), np.stack([np.eye(3)] * 2),
                                         **kwargs)


@pytest.mark.parametrize('kwargs, match', [
    ({'position_tolerance': -0.001}, 'position_tolerance'),
    ({'angle_tolerance': -0.1}, 'angle_tolerance'),
    ({'angle_tolerance': 2.0}, 'angle_tolerance'),
    ({'width_tolerance': math.nan}, 'width_tolerance'),
    ({'widths': [0.02]}, 'widths'),
    ({'widths': [0.02, math.inf]}, 'widths'),
])
def test_twins_reject_bad_arguments(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        distinct.half_turn_twins(np.zeros((2, 3)), np.stack([np.eye(3)] * 2), **kwargs)


def test_bad_poses_are_rejected():
    rotations = np.stack([np.eye(3)] * 2)
    with pytest.raises(ParameterError, match='same number'):
        distinct.non_maximum_suppression(np.zeros((3, 3)), rotations)
    with pytest.raises(ParameterError, match='positions'):
        distinct.non_maximum_suppression(np.zeros((2, 2)), rotations)
    with pytest.raises(ParameterError, match='positions'):
        distinct.half_turn_twins(np.array([[0, 0, 0], [0, 0, math.nan]]), rotations)
    with pytest.raises(ParameterError, match=r'rotations\[1\]'):
        distinct.non_maximum_suppression(np.zeros((2, 3)),
                                         np.stack([np.eye(3), np.diag([1.0, 1.0, -1.0])]))
    with pytest.raises(ParameterError, match='shape'):
        distinct.half_turn_twins(np.zeros((1, 3)), np.eye(3))
    with pytest.raises(ParameterError, match='shape'):
        distinct.orientation_distances(np.stack([np.eye(3)] * 2), np.eye(3)[None])


# ---- contact pairs first ------------------------------------------------------------------

def _closing_angle(a, b):
    """Angle between the closing axes (y columns) of two rotations, either sign, radians."""
    cosine = abs(float(a[:, 1] @ b[:, 1]))
    return math.acos(min(1.0, cosine))


def _reference_contact_pairs_first(positions, rotations, min_distance, min_angle):
    firsts = []
    for i in range(len(positions)):
        if not any(np.linalg.norm(positions[i] - positions[k]) <= min_distance
                   and _closing_angle(rotations[k], rotations[i]) <= min_angle
                   for k in firsts):
            firsts.append(i)
    return firsts + [i for i in range(len(positions)) if i not in firsts]


def test_contact_pairs_first_of_a_hand_made_set():
    # Closing along world y at the origin, approached from +z, then turned 90 deg and 180 deg
    # about the closing axis (same two contacts, other approaches); one grasp 3 cm away; one
    # at the origin closing along x (another pair of contacts).
    rotations = np.array([np.eye(3), _rot('y', 90), _rot('y', 180), np.eye(3), _rot('z', 90)])
    positions = np.array([[0, 0, 0], [0.002, 0, 0], [0, 0.003, 0], [0.03, 0, 0], [0, 0, 0]],
                         dtype=float)
    order = distinct.contact_pairs_first(positions, rotations)
    assert order.tolist() == [0, 3, 4, 1, 2]
    # The pads swapped (closing axis reversed) close on the same two places.
    swapped = rotations.copy()
    swapped[1] = swapped[1] @ HALF_TURN
    assert distinct.contact_pairs_first(positions, swapped).tolist() == [0, 3, 4, 1, 2]
    # A closing axis 20 deg off is another pair at 15 deg, the same pair at 25 deg.
    tilted = rotations.copy()
    tilted[1] = _rot('x', 20)
    assert distinct.contact_pairs_first(positions, tilted).tolist() == [0, 1, 3, 4, 2]
    assert distinct.contact_pairs_first(positions, tilted,
                                        min_angle=math.radians(25)).tolist() == [0, 3, 4, 1, 2]


def test_contact_pairs_first_matches_a_loop_reference():
    positions, rotations, _ = _clustered_grasps(seed=13)
    for min_distance, min_angle in ((0.01, math.radians(15)), (0.004, math.radians(8))):
        expected = _reference_contact_pairs_first(positions, rotations, min_distance,
                                                  min_angle)
        got = distinct.contact_pairs_first(positions, rotations, min_distance, min_angle)
        assert got.tolist() == expected
        assert sorted(got.tolist()) == list(range(len(positions)))
        assert expected != list(range(len(positions)))  # something moved


def test_contact_pairs_first_rejects_bad_thresholds():
    positions, rotations = np.zeros((2, 3)), np.array([np.eye(3)] * 2)
    with pytest.raises(ParameterError, match='min_angle'):
        distinct.contact_pairs_first(positions, rotations, min_angle=2.0)
    with pytest.raises(ParameterError, match='min_distance'):
        distinct.contact_pairs_first(positions, rotations, min_distance=-1.0)
    assert distinct.contact_pairs_first(np.zeros((0, 3)), np.zeros((0, 3, 3))).tolist() == []
