"""Tests of mechanics.wrenches: linearised soft-finger and point-contact wrench sets."""

import math

import numpy as np
import pytest
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.mechanics import wrenches
from scipy.spatial import ConvexHull

POINTS = np.array([[0.01, -0.03, 0.002], [0.0, 0.03, -0.001]])
NORMALS = np.array([[0.0, 1.0, 0.0], [0.1, -1.0, 0.05]]) / np.linalg.norm(
    [[0.0, 1.0, 0.0], [0.1, -1.0, 0.05]], axis=1)[:, None]
E_N = np.array([0.006, 0.004])
REF = np.array([0.001, 0.002, -0.003])
MU = 0.5
SCALE = 0.05


def _decompose(rows, point, normal, e_n):
    """Split wrench rows into normal force, tangential force, torsion and the off-normal rest."""
    force = rows[:, :3]
    torque = rows[:, 3:] * SCALE - np.cross(point - REF, force)
    f_n = force @ normal
    f_t = force - f_n[:, None] * normal
    tau_n = torque @ normal
    rest = torque - tau_n[:, None] * normal
    return f_n, f_t, tau_n / e_n, rest


@pytest.mark.parametrize('n_edges, levels', [(8, 1), (6, 3), (3, 1), (12, 2)])
def test_soft_finger_wrenches_lie_on_the_friction_ellipsoid(n_edges, levels):
    rows = wrenches.soft_finger_wrenches(POINTS, NORMALS, E_N, MU, SCALE, n_edges, REF,
                                         torsion_levels=levels)
    per = wrenches.wrenches_per_contact(n_edges, levels)
    assert per == n_edges * levels + 2
    assert rows.shape == (2 * per, 6) and rows.dtype == np.float64
    for i, sl in enumerate(wrenches.contact_slices(2, per)):
        f_n, f_t, torsion, rest = _decompose(rows[sl], POINTS[i], NORMALS[i], E_N[i])
        np.testing.assert_allclose(f_n, 1.0, atol=1e-12)  # unit normal force
        np.testing.assert_allclose(rest, 0.0, atol=1e-12)  # torsion only about the normal
        # Eq. 12 at p = 1, on the boundary: f_t^2 + tau_n^2 / e_n^2 = mu^2.
        np.testing.assert_allclose(np.sum(f_t ** 2, axis=1) + torsion ** 2, MU ** 2, atol=1e-12)
        # The poles (pure torsion +- mu e_n) and n_edges directions per level.
        assert np.sum(np.isclose(np.abs(torsion), MU)) == 2
        assert len(np.unique(np.round(torsion, 9))) == levels + 2
        # Each level: n_edges equally spaced tangential directions.
        for level in np.unique(np.round(torsion[np.abs(torsion) < MU - 1e-9], 9)):
            ring = f_t[np.isclose(torsion, level)]
            assert len(ring) == n_edges
            angles = np.sort(np.mod(np.arctan2(ring @ np.cross(NORMALS[i], ring[0]) /
                                               np.linalg.norm(ring[0]),
                                               ring @ ring[0] / np.linalg.norm(ring[0])),
                                    2 * math.pi))
            np.testing.assert_allclose(np.diff(angles), 2 * math.pi / n_edges, atol=1e-9)


def test_torsion_makes_two_contacts_span_six_dimensions():
    # Antipodal contacts: point contacts span 5 wrench dimensions, soft fingers all 6.
    points = np.array([[0, -0.03, 0], [0, 0.03, 0.0]])
    normals = np.array([[0, 1.0, 0], [0, -1.0, 0]])
    soft = wrenches.soft_finger_wrenches(points, normals, [0.005, 0.005], MU, SCALE, 8,
                                         np.zeros(3))
    point = wrenches.point_contact_wrenches(points, normals, MU, SCALE, 8, np.zeros(3))
    assert point.shape == (16, 6)
    assert np.linalg.matrix_rank(point, tol=1e-9) == 5
    assert np.linalg.matrix_rank(soft, tol=1e-9) == 6
    zero = wrenches.soft_finger_wrenches(points, normals, [0.0, 0.0], MU, SCALE, 8, np.zeros(3))
    assert np.linalg.matrix_rank(zero, tol=1e-9) == 5


def test_point_contact_wrenches_are_cone_edges():
    rows = wrenches.point_contact_wrenches(POINTS, NORMALS, MU, SCALE, 5, REF)
    for i in range(2):
        force = rows[5 * i:5 * i + 5, :3]
        np.testing.assert_allclose(force @ NORMALS[i], 1.0, atol=1e-12)
        tangential = force - np.outer(force @ NORMALS[i], NORMALS[i])
        np.testing.assert_allclose(np.linalg.norm(tangential, axis=1), MU, atol=1e-12)
        np.testing.assert_allclose(rows[5 * i:5 * i + 5, 3:] * SCALE,
                                   np.cross(POINTS[i] - REF, force), atol=1e-15)


def test_wrenches_turn_with_a_rigid_motion():
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    shift = np.array([0.2, -0.1, 0.4])
    tangents = np.array([[1.0, 0, 0], [1.0, 0, 0]])
    base = wrenches.soft_finger_wrenches(POINTS, NORMALS, E_N, MU, SCALE, 8, REF,
                                         torsion_levels=3, tangents=tangents)
    moved = wrenches.soft_finger_wrenches(POINTS @ rot.T + shift, NORMALS @ rot.T, E_N, MU, SCALE,
                                          8, rot @ REF + shift, torsion_levels=3,
                                          tangents=tangents @ rot.T)
    np.testing.assert_allclose(moved[:, :3], base[:, :3] @ rot.T, atol=1e-12)
    np.testing.assert_allclose(moved[:, 3:], base[:, 3:] @ rot.T, atol=1e-12)


def test_tangent_frames_are_orthonormal_and_follow_the_preference():
    normals = np.array([[0, 0, 1.0], [0.6, 0.8, 0], [1.0, 0, 0]])
    t1, t2 = wrenches.tangent_frames(normals)
    for n, a, b in zip(normals, t1, t2):
        assert abs(a @ n) < 1e-12 and abs(b @ n) < 1e-12 and abs(a @ b) < 1e-12
        np.testing.assert_allclose(np.cross(a, b), n, atol=1e-12)
    t1, _ = wrenches.tangent_frames(normals[:1], tangents=[1.0, 0.0, 0.3])
    np.testing.assert_allclose(t1[0], [1.0, 0, 0], atol=1e-12)


@pytest.mark.parametrize('change', [
    {'points': np.zeros((2, 2))},
    {'normals': np.zeros((2, 3))},
    {'points': np.array([[math.nan, 0, 0], [0, 0, 0]])},
    {'e_n': [-0.001, 0.002]},
    {'e_n': [math.inf, 0.002]},
    {'mu': -0.1},
    {'torque_scale': 0.0},
    {'n_edges': 2},
    {'n_edges': 4.5},
    {'torsion_levels': 0},
    {'reference_point': [0, 0]},
    {'tangents': NORMALS},
    {'tangents': [[1.0, 0.0]]},
    {'e_n': [0.001, 0.002, 0.003]},
    {'n_edges': math.nan},
    {'n_edges': '8'},
])
def test_soft_finger_wrenches_reject_bad_input(change):
    args = {'points': POINTS, 'normals': NORMALS, 'e_n': E_N, 'mu': MU, 'torque_scale': SCALE,
            'n_edges': 8, 'reference_point': REF}
    args.update(change)
    with pytest.raises(ParameterError):
        wrenches.soft_finger_wrenches(**args)


def test_contact_slices_cover_the_rows():
    slices = wrenches.contact_slices(3, 10)
    assert slices == [slice(0, 10), slice(10, 20), slice(20, 30)]


def test_default_linearisation_is_inscribed_as_documented():
    # In the scaled space (f_t1, f_t2, tau_n / e_n) / mu the samples lie on the unit sphere; the
    # hull's inradius is how much of the ellipsoid the linearisation keeps in its worst direction.
    for levels, inradius in ((1, 0.6786), (3, 0.8833)):
        rows = wrenches.soft_finger_wrenches(np.zeros((1, 3)), [[0, 0, 1.0]], [1.0], 1.0, 1.0, 8,
                                             np.zeros(3), torsion_levels=levels)
        scaled = np.column_stack([rows[:, 0], rows[:, 1], rows[:, 5]])
        np.testing.assert_allclose(np.linalg.norm(scaled, axis=1), 1.0, atol=1e-12)
        hull = ConvexHull(scaled)
        assert -hull.equations[:, -1].max() == pytest.approx(inradius, abs=1e-4)
