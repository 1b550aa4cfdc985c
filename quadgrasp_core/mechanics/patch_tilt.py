"""
What a flat pad's contact patch resists beyond a soft point contact: tilting moments.

A point contact (``holding``) carries a normal force, friction and a torsion about the normal;
a pad pressed over a patch also carries moments about the two axes in its plane, because its
pressure centroid moves within the patch. Model (Winkler layer under a rigid pad, no tension):
while the whole patch stays in contact the pressure is linear over it and its centroid lies in
the patch's kern (``kern_vertices``: a rectangle's is the rhombus with vertices at a third of
the half-extents, ``|x| / a + |z| / b <= 1/3``; a circle's the disc of a quarter radius). A
rigid pad could move the centroid to the patch's edge (three times as far): the kern is the
conservative limit that keeps the whole pad loaded. ``min_grip_force_tilt`` is the minimum
grip force of a coupled two-finger grasp when each pad's normal force may act anywhere in its
kern (a linear programme: every kern vertex with every vertex of the linearised soft-finger
limit surface of ``limit_surface``). Derivation and checks: docs/holding.md ("Pad tilt").
"""

import math

import numpy as np
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.mechanics.limit_surface import friction_polytope
from quadgrasp_core.mechanics.statics import force_interval, tangent_frames

__all__ = ['KERN_FRACTION_CIRCLE', 'KERN_FRACTION_RECTANGLE', 'kern_vertices',
           'min_grip_force_tilt']

#: A rectangle's kern reaches this fraction of each half-extent along its axes (L / 6).
KERN_FRACTION_RECTANGLE = 1.0 / 3.0
#: A circle's kern is the disc of this fraction of its radius.
KERN_FRACTION_CIRCLE = 0.25


def kern_vertices(centres, e1, e2, half_width, half_length):
    """
    Return the kern's vertices of rectangular patches, (k, 4, 3) float64 metres.

    ``centres`` (k, 3) metres: the rectangles' centres; ``e1``, ``e2`` (k, 3) unit: their
    in-plane axes; ``half_width``, ``half_length`` metres (floats or (k,)): the half-extents
    along them. The vertices are ``centre +- fraction * half_width * e1`` and
    ``centre +- fraction * half_length * e2`` (``KERN_FRACTION_RECTANGLE``).
    """
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    hw = np.broadcast_to(np.asarray(half_width, dtype=np.float64), (len(centres),))
    hl = np.broadcast_to(np.asarray(half_length, dtype=np.float64), (len(centres),))
    if not (np.all(np.isfinite(hw)) and np.all(hw >= 0.0) and np.all(np.isfinite(hl))
            and np.all(hl >= 0.0)):
        raise ParameterError('the half-extents of a patch must be finite and >= 0 m')
    a = KERN_FRACTION_RECTANGLE * hw[:, None] * np.asarray(e1, dtype=np.float64).reshape(-1, 3)
    b = KERN_FRACTION_RECTANGLE * hl[:, None] * np.asarray(e2, dtype=np.float64).reshape(-1, 3)
    return np.stack([centres + a, centres - a, centres + b, centres - b], axis=1)


def _interval(kerns, normals, t1, t2, e_n, mu, weight, com, direction, vertices):
    """Return (f_min, f_max) of one grasp and one gravity direction by linprog."""
    nv = len(vertices)
    length = max(float(np.linalg.norm(kerns - com, axis=-1).max()), 1e-12)
    blocks = []
    for i in range(2):
        force = normals[i][None, :] + mu * (vertices[:, :1] * t1[i] + vertices[:, 1:2] * t2[i])
        torsion = mu * e_n[i] * vertices[:, 2:3] * normals[i][None, :]
        for point in kerns[i]:
            torque = np.cross(point - com, force) + torsion
            blocks.append((i, np.concatenate([force, torque / length], axis=1).T))
    width = len(blocks) * nv
    a_eq = np.zeros((8, width + 2))
    for j, (i, block) in enumerate(blocks):
        a_eq[:6, j * nv:(j + 1) * nv] = block
        a_eq[6 + i, j * nv:(j + 1) * nv] = 1.0
    a_eq[6:8, width] = -1.0          # f_1 = f + shift, f_2 = f - shift (coupled fingers)
    a_eq[6, width + 1] = -1.0
    a_eq[7, width + 1] = 1.0
    scale = weight if weight > 0.0 else 1.0
    b_eq = np.zeros(8)
    b_eq[:3] = -weight * direction / scale
    bounds = [(0.0, None)] * (width + 1) + [(None, None)]
    return force_interval(a_eq, b_eq, bounds, width, scale)


def min_grip_force_tilt(kerns, normals, tangents, e_n, mu, weight, center_of_mass,
                        gravity_dirs, n_edges=8, max_force=math.inf):
    """
    Return the least per-finger force that holds the weight with tilting pads, newtons.

    Parameters
    ----------
    kerns : (2, m, 3) float64, metres
        The vertices of each pad's kern (``kern_vertices``): where its normal force may act.
    normals : (2, 3) float64, unit
        The pads' normals, into the object.
    tangents : (3,) float64
        The first tangent of both friction frames (the gripper's x axis).
    e_n : (2,) float64, metres
        Torsional eccentricities.
    mu : float
        Friction coefficient.
    weight : float, newtons
        The object's weight.
    center_of_mass : (3,) float64, metres
        Where it acts.
    gravity_dirs : (s, 3) float64
        Gravity directions; one force must hold them all.
    n_edges : int
        Friction edges of the linearised limit surface (``limit_surface.friction_polytope``).
    max_force : float, newtons
        Forces above it count as not holding.

    Returns
    -------
    float
        The force (inf: no force up to ``max_force`` holds every direction).

    """
    kerns = np.asarray(kerns, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64).reshape(2, 3)
    if kerns.ndim != 3 or kerns.shape[0] != 2 or kerns.shape[2] != 3 or kerns.shape[1] < 1:
        raise ParameterError(f'kerns must have shape (2, m, 3), got {kerns.shape}')
    if not (math.isfinite(mu) and mu >= 0.0 and math.isfinite(weight) and weight >= 0.0):
        raise ParameterError(f'mu and weight must be finite and >= 0, got {mu!r}, {weight!r}')
    t1, t2 = tangent_frames(normals, np.asarray(tangents, dtype=np.float64).reshape(1, 3))
    vertices, _, _ = friction_polytope(n_edges)
    com = np.asarray(center_of_mass, dtype=np.float64).reshape(3)
    lows, highs = [], []
    for direction in np.asarray(gravity_dirs, dtype=np.float64).reshape(-1, 3):
        direction = direction / np.linalg.norm(direction)
        low, high = _interval(kerns, normals, t1, t2, np.asarray(e_n, dtype=np.float64),
                              float(mu), float(weight), com, direction, vertices)
        lows.append(low)
        highs.append(high)
    force = max(lows)
    if not force <= max_force or force > min(highs) * (1.0 + 1e-9):
        return math.inf
    return float(force)
