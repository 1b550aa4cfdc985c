"""
The statics of a two-finger soft-contact grasp: the interval of grip forces that hold a load.

The model and its notation are those of ``holding`` (which checks the inputs and reduces over
gravity directions); the limit surface is the polytope Q of ``limit_surface``. Both solvers
return, per grasp and gravity direction, the least and the largest holding grip force
(inf, inf: none holds).

Reduction (the fast path, ``method='closed_form'``). With opposed normals n_2 = -n_1 = -n the
statics split: the force along n fixes f_1 - f_2 (0 or -w g . n, see ``holding``), the force in the
tangent plane and the torque perpendicular to n are four equations in the four tangential
unknowns T_1, T_2 and give them in closed form, affine in f::

    L = n . (p_2 - p_1) > 0                 (the grasp width)
    delta = (p_1 - p_2) + L n               (offset of the points, perpendicular to n)
    T_2 = -n x ((p_1 - c) x W_t - m_d) / L + f delta / L,    T_1 = -W_t - T_2

with W_t the tangential part of the load and m_d = (f_1 - f) (p_1 + p_2 - 2 c) x n the torque of
the unequal normal forces. The torque about n fixes only the sum of the two torsions,
tau_1 - tau_2 = M_0 = n . ((p_1 - c) x W_t + delta x T_2(0)), independent of f (the
squeeze's own torque has no component along n). One unknown is left, the split alpha of M_0
between the contacts: the grasp holds at f iff some alpha puts both contacts inside f_i mu Q,
a linear program in the two variables (f, alpha). It is solved exactly by Fourier-Motzkin
elimination of alpha: every pair of facet inequalities with opposite alpha coefficients gives a
bound on f. The holding set of f is an interval [f_min, f_max] (a ray meets a convex set in a
segment); f_max is inf unless the points are so far offset (|delta| / L above the friction
available) that the squeeze itself tips the object, and then too high a force loses the grasp.

Contacts whose normals are not opposed (``holding.ANTIPARALLEL_TOLERANCE``) are solved by the
reference LP (``lp_interval``: ``scipy.optimize.linprog`` with HiGHS over the vertices of Q as
generators, one gravity direction at a time, about a millisecond each).
"""

import math

import numpy as np
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.limit_surface import friction_polytope
from scipy.optimize import linprog

__all__ = ['AXIAL_LOAD_TOLERANCE', 'INTERVAL_RELATIVE', 'closed_form_intervals', 'lp_interval',
           'tangent_frames']

#: With equal normal forces and opposed normals, a load whose component along the closing axis
#: exceeds this fraction of the weight cannot be held (inf).
AXIAL_LOAD_TOLERANCE = 1e-9
# Relative size (to its terms) under which a Fourier-Motzkin coefficient of f counts as zero.
_ZERO_RELATIVE = 1e-11
# A bound 0 f <= R with R below minus this fraction of the largest term is violated.
_VIOLATION_RELATIVE = 1e-9
#: Relative slack when comparing the two ends of a holding interval.
INTERVAL_RELATIVE = 1e-9


def tangent_frames(normals, tangents):
    """Return unit tangents t1 (projected tangents or least-aligned axis) and t2 = n x t1."""
    if tangents is None:
        axis = np.eye(3)[np.argmin(np.abs(normals), axis=-1)]
    else:
        axis = np.broadcast_to(tangents, normals.shape)
    t1 = axis - np.sum(axis * normals, axis=-1)[..., None] * normals
    norm = np.linalg.norm(t1, axis=-1)
    if np.any(norm < 1e-9):
        raise ParameterError('tangents must not be parallel to the contact normals')
    t1 = t1 / norm[..., None]
    return t1, np.cross(normals, t1)


# ----------------------------------------------------------------------------- closed form


def closed_form_intervals(points, axis, t1, t2, e_n, mu, weight, com, dirs, n_edges, coupled):
    """
    Solve the opposed-normal problem exactly for b grasps and s directions.

    Returns the (b, s) minimum and maximum holding forces (inf, inf when none holds).
    """
    _, h, g = friction_polytope(n_edges)
    up, down = h[:, 2] > 0.0, h[:, 2] < 0.0
    h_up, g_up, h_down, g_down = h[up], g[up], h[down], g[down]
    n = axis
    p1, p2 = points[:, 0], points[:, 1]
    r1 = p1 - com
    d = p1 - p2
    width = -np.einsum('bj,bj->b', d, n)
    delta = d + width[:, None] * n                                        # (b, 3)
    load = weight[:, None, None] * dirs[None, :, :]                       # (b, s, 3)
    axial = np.einsum('bsj,bj->bs', load, n)
    load_t = load - axial[..., None] * n[:, None, :]
    if coupled:
        shift = -0.5 * axial                                              # f_1 - f, (b, s)
        bad_axial = np.zeros(axial.shape, dtype=bool)
    else:
        shift = np.zeros_like(axial)
        bad_axial = np.abs(axial) > AXIAL_LOAD_TOLERANCE * np.maximum(weight, 1e-300)[:, None]
    m_shift = shift[..., None] * np.cross(p1 + p2 - 2.0 * com, n)[:, None, :]
    q = np.cross(r1[:, None, :], load_t) - m_shift
    a2 = -np.cross(n[:, None, :], q) / width[:, None, None]               # (b, s, 3)
    b2 = delta / width[:, None]                                           # (b, 3)
    a1 = -load_t - a2
    b1 = -b2
    m0 = (np.einsum('bj,bsj->bs', n, np.cross(r1[:, None, :], load_t))
          + np.einsum('bj,bsj->bs', n, np.cross(delta[:, None, :], a2)))

    def frame(vector):
        """Return components along (t1, t2) of (b, 3) or (b, s, 3) vectors."""
        if vector.ndim == 2:
            return np.stack([np.sum(vector * t1, -1), np.sum(vector * t2, -1)], -1)
        return np.stack([np.einsum('bsj,bj->bs', vector, t1),
                         np.einsum('bsj,bj->bs', vector, t2)], -1)

    a1c, a2c, b1c, b2c = frame(a1), frame(a2), frame(b1), frame(b2)
    mu_ = mu[:, None]
    e1, e2 = e_n[:, 0], e_n[:, 1]
    soft1, soft2 = (e1 > 0.0)[:, None], (e2 > 0.0)[:, None]
    e1s, e2s = np.where(e1 > 0.0, e1, 1.0)[:, None], np.where(e2 > 0.0, e2, 1.0)[:, None]

    # Rows c f + d alpha <= r. alpha is the torsion of contact 1 about n; contact 2 carries
    # M_0 - alpha. Contact 1 rows: c = h12.b1 - mu g, d = h3 / e1, r = mu g shift - h12.a1.
    # Contact 2 rows: c = h12.b2 - mu g, d = -h3 / e2, r = -mu g shift - h12.a2 - h3 M_0 / e2.
    # A contact with e = 0 carries no torsion: its rows become alpha <= . and -alpha <= .
    def rows(hh, gg, bc, ac, e_safe, soft, sign, torsion):
        c = bc @ hh[:, :2].T - mu_ * gg[None, :]                          # (b, k)
        dd = sign * hh[None, :, 2] / e_safe                               # (b, k)
        r = (sign * mu_[:, :, None] * gg[None, None, :] * shift[..., None]
             - ac @ hh[:, :2].T)                                          # (b, s, k)
        if torsion:
            r = r - hh[None, None, :, 2] * m0[..., None] / e_safe[..., None]
        one = np.sign(dd)
        c = np.where(soft, c, 0.0)
        dd = np.where(soft, dd, one)
        bound = (m0[..., None] if torsion else np.zeros_like(m0)[..., None]) * one[:, None, :]
        r = np.where(soft[..., None], r, bound)
        return c, dd, r

    c1u, d1u, r1u = rows(h_up, g_up, b1c, a1c, e1s, soft1, 1.0, False)
    c1d, d1d, r1d = rows(h_down, g_down, b1c, a1c, e1s, soft1, 1.0, False)
    c2u, d2u, r2u = rows(h_up, g_up, b2c, a2c, e2s, soft2, -1.0, True)
    c2d, d2d, r2d = rows(h_down, g_down, b2c, a2c, e2s, soft2, -1.0, True)
    # Rows free of alpha: f >= 0, f_1, f_2 >= 0, each tangential force inside the friction
    # polygon (the projection of Q, redundant for a soft contact, the limit for e = 0).
    phi = 2.0 * math.pi * (np.arange(n_edges) + 0.5) / n_edges
    u = np.column_stack([np.cos(phi), np.sin(phi)])
    gp = math.cos(math.pi / n_edges)
    cz = np.concatenate([np.full((len(points), 3), -1.0), b1c @ u.T - mu_ * gp,
                         b2c @ u.T - mu_ * gp], axis=-1)
    rz = np.concatenate([np.zeros_like(shift)[..., None], shift[..., None], -shift[..., None],
                         mu_[:, :, None] * gp * shift[..., None] - a1c @ u.T,
                         -mu_[:, :, None] * gp * shift[..., None] - a2c @ u.T], axis=-1)
    cz = np.broadcast_to(cz[:, None, :], rz.shape)
    # Fourier-Motzkin: an upper bound of alpha (d > 0: contact 1 up facets, contact 2 down
    # facets) and a lower one (d < 0) give (c_p (-d_q) + c_q d_p) f <= r_p (-d_q) + r_q d_p.
    # Pairs within one contact only say that its tangential force lies in the projection of
    # f_i mu Q, the friction polygon, already among the alpha-free rows: only the cross pairs
    # (contact 1 up with contact 2 up, contact 1 down with contact 2 down) are formed.
    b_, s_ = rz.shape[:2]
    cs, rs, zs = [cz], [rz], [np.abs(cz) <= _ZERO_RELATIVE * (np.abs(cz) + mu_[:, :, None])]
    r_ref = np.max(np.abs(rz), axis=-1)
    for cp, dp, rp, cn, dn, rn in ((c1u, d1u, r1u, c2u, d2u, r2u),
                                   (c2d, d2d, r2d, c1d, d1d, r1d)):
        pair_c = cp[:, :, None] * (-dn[:, None, :]) + cn[:, None, :] * dp[:, :, None]
        scale = np.abs(cp[:, :, None] * dn[:, None, :]) + np.abs(cn[:, None, :] * dp[:, :, None])
        pair_r = (rp[:, :, :, None] * (-dn[:, None, None, :])
                  + rn[:, :, None, :] * dp[:, None, :, None]).reshape(b_, s_, -1)
        r_ref = np.maximum(r_ref, np.max(np.abs(rp), axis=-1) * np.max(np.abs(dn), axis=-1)
                           [:, None] + np.max(np.abs(rn), axis=-1)
                           * np.max(np.abs(dp), axis=-1)[:, None])
        cs.append(np.broadcast_to(pair_c.reshape(b_, 1, -1), pair_r.shape))
        rs.append(pair_r)
        zs.append(np.broadcast_to((np.abs(pair_c) <= _ZERO_RELATIVE * scale).reshape(b_, 1, -1),
                                  pair_r.shape))
    all_c = np.concatenate(cs, axis=-1)
    all_r = np.concatenate(rs, axis=-1)
    zero = np.concatenate(zs, axis=-1)
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = all_r / np.where(zero, 1.0, all_c)
    lower = np.max(np.where(~zero & (all_c < 0.0), ratio, -np.inf), axis=-1)
    upper = np.min(np.where(~zero & (all_c > 0.0), ratio, np.inf), axis=-1)
    # A row 0 f <= R needs R >= 0 (up to rounding, relative to the problem's largest term).
    violated = np.any(zero & (all_r < -_VIOLATION_RELATIVE * r_ref[..., None]), axis=-1)
    lower = np.maximum(lower, 0.0)
    empty = (violated | bad_axial
             | (lower > upper + INTERVAL_RELATIVE * np.maximum(np.abs(upper), 1e-300)))
    f_min = np.where(empty, np.inf, lower)
    f_max = np.where(empty, np.inf, np.maximum(upper, lower))
    return f_min, f_max


# ------------------------------------------------------------------------------ reference LP


def lp_interval(points, normals, t1, t2, e_n, mu, weight, com, direction, n_edges, coupled):
    """Return (f_min, f_max) of one grasp and direction by linprog over the generators."""
    vertices, _, _ = friction_polytope(n_edges)
    nv = len(vertices)
    length = max(np.linalg.norm(points - com, axis=1).max(),
                 np.linalg.norm(points[1] - points[0]), 1e-12)
    columns = []
    for i in range(2):
        force = (normals[i][None, :] + mu * (vertices[:, :1] * t1[i] + vertices[:, 1:2] * t2[i]))
        torque = (np.cross(points[i] - com, force)
                  + mu * e_n[i] * vertices[:, 2:3] * normals[i][None, :])
        columns.append(np.concatenate([force, torque / length], axis=1).T)        # (6, nv)
    scale = weight if weight > 0.0 else 1.0
    extra = 2 if coupled else 1
    a_eq = np.zeros((8, 2 * nv + extra))
    a_eq[:6, :nv] = columns[0]
    a_eq[:6, nv:2 * nv] = columns[1]
    a_eq[6, :nv] = 1.0
    a_eq[7, nv:2 * nv] = 1.0
    a_eq[6:8, 2 * nv] = -1.0
    if coupled:
        a_eq[6, 2 * nv + 1] = -1.0     # f_1 = f + shift
        a_eq[7, 2 * nv + 1] = 1.0      # f_2 = f - shift
    b_eq = np.zeros(8)
    b_eq[:3] = -weight * direction / scale
    bounds = [(0.0, None)] * (2 * nv + 1) + ([(None, None)] if coupled else [])
    cost = np.zeros(2 * nv + extra)
    cost[2 * nv] = 1.0
    low = linprog(cost, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method='highs')
    if low.status == 2:
        return math.inf, math.inf
    if low.status != 0:
        raise RuntimeError(f'linprog failed: {low.message}')
    high = linprog(-cost, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method='highs')
    f_max = math.inf if high.status == 3 else -high.fun * scale
    return low.fun * scale, f_max
