"""
The statics of a two-finger soft-contact grasp: the interval of grip forces that hold a load.

The model and its notation are those of ``holding`` (which checks the inputs and reduces over
gravity directions); the limit surface is the polytope Q of ``limit_surface``. Both solvers
return, per grasp and gravity direction, the least and the largest holding grip force (inf,
inf: none holds): ``closed_form_intervals`` for opposed normals (exact Fourier-Motzkin
elimination, numba kernel ``_nb_intervals``), ``lp_interval`` the reference LP (HiGHS) for
any normals. Derivation and cost: ``docs/holding.md``, "Reduction of the opposed-normal case
to a two-variable LP".
"""

import math

import numba
import numpy as np
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.mechanics.limit_surface import friction_polytope
from scipy.optimize import linprog

__all__ = ['AXIAL_LOAD_TOLERANCE', 'INTERVAL_RELATIVE', 'closed_form_intervals', 'force_interval',
           'lp_interval', 'tangent_frames']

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
    return t1, _cross(normals, t1)


def _cross(a, b):
    """
    Return the cross products of ``a`` and ``b``, (..., 3) arrays, broadcast.

    The products and differences of ``np.cross`` (the same values), without its axis
    handling, which costs more than the arithmetic on the small arrays here.
    """
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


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
    # (b, s, 3); dirs (s, 3) shared or (b, s, 3) per grasp.
    load = weight[:, None, None] * (dirs if dirs.ndim == 3 else dirs[None, :, :])
    axial = np.einsum('bsj,bj->bs', load, n)
    load_t = load - axial[..., None] * n[:, None, :]
    if coupled:
        shift = -0.5 * axial                                              # f_1 - f, (b, s)
        bad_axial = np.zeros(axial.shape, dtype=bool)
    else:
        shift = np.zeros_like(axial)
        bad_axial = np.abs(axial) > AXIAL_LOAD_TOLERANCE * np.maximum(weight, 1e-300)[:, None]
    m_shift = shift[..., None] * _cross(p1 + p2 - 2.0 * com, n)[:, None, :]
    load_torque = _cross(r1[:, None, :], load_t)
    q = load_torque - m_shift
    a2 = -_cross(n[:, None, :], q) / width[:, None, None]                 # (b, s, 3)
    b2 = delta / width[:, None]                                           # (b, 3)
    a1 = -load_t - a2
    b1 = -b2
    m0 = (np.einsum('bj,bsj->bs', n, load_torque)
          + np.einsum('bj,bsj->bs', n, _cross(delta[:, None, :], a2)))

    def frame(vector):
        """Return components along (t1, t2) of (b, 3) or (b, s, 3) vectors."""
        if vector.ndim == 2:
            return np.stack([np.sum(vector * t1, -1), np.sum(vector * t2, -1)], -1)
        return np.stack([np.einsum('bsj,bj->bs', vector, t1),
                         np.einsum('bsj,bj->bs', vector, t2)], -1)

    a1c, a2c, b1c, b2c = frame(a1), frame(a2), frame(b1), frame(b2)
    e1, e2 = e_n[:, 0], e_n[:, 1]
    soft1, soft2 = e1 > 0.0, e2 > 0.0
    e1s, e2s = np.where(soft1, e1, 1.0), np.where(soft2, e2, 1.0)
    # The alpha-free rows' friction polygons (the projection of Q): n_edges directions at the
    # midpoints between the vertices' azimuths, at distance cos(pi / n_edges).
    phi = 2.0 * math.pi * (np.arange(n_edges) + 0.5) / n_edges
    u = np.column_stack([np.cos(phi), np.sin(phi)])
    gp = math.cos(math.pi / n_edges)

    def c64(array):
        return np.ascontiguousarray(array, dtype=np.float64)

    # The tangential components against the facet normals and polygon directions, (b, k) and
    # (b, s, k): numpy's products, the rest of each row is formed by ``_nb_intervals``.
    f_min, f_max = _nb_intervals(
        c64(g_up), c64(h_up[:, 2]), c64(g_down), c64(h_down[:, 2]), gp,
        c64(b1c @ h_up[:, :2].T), c64(b1c @ h_down[:, :2].T), c64(b2c @ h_up[:, :2].T),
        c64(b2c @ h_down[:, :2].T), c64(a1c @ h_up[:, :2].T), c64(a1c @ h_down[:, :2].T),
        c64(a2c @ h_up[:, :2].T), c64(a2c @ h_down[:, :2].T), c64(b1c @ u.T), c64(b2c @ u.T),
        c64(a1c @ u.T), c64(a2c @ u.T), c64(mu), c64(e1s), c64(e2s),
        np.ascontiguousarray(soft1), np.ascontiguousarray(soft2), c64(shift), c64(m0))
    f_min[bad_axial] = np.inf
    f_max[bad_axial] = np.inf
    return f_min, f_max


@numba.njit(cache=True, nogil=True, inline='always')
def _nb_nan_max(a, b):
    """Return max(a, b), NaN when either is NaN (``np.maximum``)."""
    if a != a or b != b:
        return math.nan
    return a if a >= b else b


@numba.njit(cache=True, nogil=True, inline='always')
def _nb_nan_min(a, b):
    """Return min(a, b), NaN when either is NaN (``np.minimum``)."""
    if a != a or b != b:
        return math.nan
    return a if a <= b else b


@numba.njit(cache=True, nogil=True)
def _nb_abs_max(values):
    """Return the largest absolute value of ``values`` (NaN when one is NaN, as ``np.max``)."""
    best = -math.inf
    for v in values:
        best = _nb_nan_max(best, abs(v))
    return best


@numba.njit(cache=True, nogil=True)
def _nb_row_coefficients(hz, gg, hb, mu, e_safe, soft, sign, c, dd):
    """
    Write the coefficients of f and alpha (``c``, ``dd``, (k,)) of one contact's facet rows.

    Rows c f + d alpha <= r; alpha is the torsion of contact 1 about n, contact 2 carries
    M_0 - alpha. Contact 1 rows: c = h12.b1 - mu g, d = h3 / e1; contact 2 rows:
    c = h12.b2 - mu g, d = -h3 / e2 (``sign``). A contact with e = 0 carries no torsion: its
    rows become alpha <= . and -alpha <= . (c = 0, d = sign(d)). ``hz`` (k,) are the facets'
    h3, ``gg`` (k,) their offsets, ``hb`` (k,) the products h12.b.
    """
    for k in range(len(hz)):
        dd[k] = sign * hz[k] / e_safe
        if soft:
            c[k] = hb[k] - mu * gg[k]
        else:
            c[k] = 0.0
            dd[k] = np.sign(dd[k])


@numba.njit(cache=True, nogil=True)
def _nb_row_bounds(hz, gg, ha, mu, shift, m0, e_safe, soft, sign, torsion, r):
    """
    Write the right-hand sides ``r`` (k,) of one contact's facet rows for one direction.

    Contact 1: r = mu g shift - h12.a1; contact 2 (``torsion``): r = -mu g shift - h12.a2
    - h3 M_0 / e2. A hard contact's bounds are 0 (contact 1) and M_0 (contact 2) times the
    row's sign of alpha. ``ha`` (k,) are the products h12.a, newtons.
    """
    for k in range(len(hz)):
        if soft:
            value = sign * mu * gg[k] * shift - ha[k]
            if torsion:
                value = value - hz[k] * m0 / e_safe
            r[k] = value
        else:
            r[k] = (m0 if torsion else 0.0) * np.sign(sign * hz[k] / e_safe)


@numba.njit(cache=True, nogil=True)
def _nb_pair_coefficients(ca, db, cb, da, pair, zero):
    """
    Fill the cross-pair coefficients ``pair[p, q] = ca[p] (-db[q]) + cb[q] da[p]`` (k, k).

    ``zero[p, q]``: the coefficient vanishes next to its terms (``_ZERO_RELATIVE``).
    """
    k = len(ca)
    for p in range(k):
        for q in range(k):
            pc = ca[p] * (-db[q]) + cb[q] * da[p]
            pair[p, q] = pc
            zero[p, q] = abs(pc) <= _ZERO_RELATIVE * (abs(ca[p] * db[q]) + abs(cb[q] * da[p]))


@numba.njit(cache=True, nogil=True)
def _nb_pair_bounds(ra, db, rb, da, pair, zero, tolerance, lower, upper, violated):
    """
    Return ``(lower, upper, violated)`` updated by the cross-pair rows of one facet group.

    Row (p, q): ``pair[p, q] f <= ra[p] (-db[q]) + rb[q] da[p]`` (``_nb_pair_coefficients``);
    a vanishing coefficient makes the row a condition on its right-hand side.
    """
    k = len(ra)
    for p in range(k):
        for q in range(k):
            r = ra[p] * (-db[q]) + rb[q] * da[p]
            pc = pair[p, q]
            if zero[p, q]:
                violated = violated or r < tolerance
            elif pc < 0.0:
                lower = _nb_nan_max(lower, r / pc)
            elif pc > 0.0:
                upper = _nb_nan_min(upper, r / pc)
    return lower, upper, violated


@numba.njit(cache=True, nogil=True)
def _nb_intervals(g_up, hz_up, g_down, hz_down, gp, hb1u, hb1d, hb2u, hb2d, ha1u, ha1d,
                  ha2u, ha2d, ub1, ub2, ua1, ua2, mu, e1s, e2s, soft1, soft2, shift, m0):
    """
    Return the (b, s) holding intervals ``f_min``, ``f_max`` by Fourier-Motzkin elimination.

    Parameters
    ----------
    g_up, hz_up, g_down, hz_down : (ku,) and (kd,) float64
        Offsets and torsion components of the facets of Q with h3 > 0 and h3 < 0.
    gp : float
        Offset of the friction polygon's sides, cos(pi / n_edges).
    hb1u, hb1d, hb2u, hb2d : (b, ku) or (b, kd) float64, newtons per newton of grip force
        h12 . b_i of each contact (1, 2) and facet group (up, down); T_i = a_i + f b_i.
    ha1u, ha1d, ha2u, ha2d : (b, s, ku) or (b, s, kd) float64, newtons
        h12 . a_i per gravity direction.
    ub1, ub2 : (b, e) float64, newtons per newton of grip force
        u . b_i with the polygon's directions u.
    ua1, ua2 : (b, s, e) float64, newtons
        u . a_i per gravity direction.
    mu, e1s, e2s : (b,) float64
        Friction coefficients and torsional eccentricities (m; 1.0 where ``soft`` is False).
    soft1, soft2 : (b,) bool
        Whether each contact carries torsion (e_n > 0).
    shift, m0 : (b, s) float64
        f_1 - f (newtons) and the torsion sum M_0 (newton metres).

    Every row is formed with the operations, in the order, of the array formulation (the
    alpha-free rows f, f_1, f_2 >= 0 and each tangential force in its friction polygon, then
    the cross pairs of contact 1's and contact 2's facets: up with up, down with down; pairs
    within one contact only restate the friction polygon), so the bounds are the same. A row
    0 f <= R needs R >= 0 up to ``_VIOLATION_RELATIVE`` of the problem's largest term.

    """
    b, s = shift.shape
    ku, kd, ne = len(g_up), len(g_down), ub1.shape[1]
    nz = 3 + 2 * ne
    c1u, d1u, c2u, d2u = np.empty(ku), np.empty(ku), np.empty(ku), np.empty(ku)
    c1d, d1d, c2d, d2d = np.empty(kd), np.empty(kd), np.empty(kd), np.empty(kd)
    r1u, r2u, r1d, r2d = np.empty(ku), np.empty(ku), np.empty(kd), np.empty(kd)
    cz = np.empty(nz)
    rz = np.empty(nz)
    zero_z = np.empty(nz, dtype=np.bool_)
    pair_cu = np.empty((ku, ku))
    zero_u = np.empty((ku, ku), dtype=np.bool_)
    pair_cd = np.empty((kd, kd))
    zero_d = np.empty((kd, kd), dtype=np.bool_)
    f_min = np.empty((b, s))
    f_max = np.empty((b, s))
    for i in range(b):
        mu_i = mu[i]
        _nb_row_coefficients(hz_up, g_up, hb1u[i], mu_i, e1s[i], soft1[i], 1.0, c1u, d1u)
        _nb_row_coefficients(hz_down, g_down, hb1d[i], mu_i, e1s[i], soft1[i], 1.0, c1d, d1d)
        _nb_row_coefficients(hz_up, g_up, hb2u[i], mu_i, e2s[i], soft2[i], -1.0, c2u, d2u)
        _nb_row_coefficients(hz_down, g_down, hb2d[i], mu_i, e2s[i], soft2[i], -1.0, c2d,
                             d2d)
        for j in range(3):
            cz[j] = -1.0
        for j in range(ne):
            cz[3 + j] = ub1[i, j] - mu_i * gp
            cz[3 + ne + j] = ub2[i, j] - mu_i * gp
        for j in range(nz):
            zero_z[j] = abs(cz[j]) <= _ZERO_RELATIVE * (abs(cz[j]) + mu_i)
        # Pairs of an upper bound of alpha (d > 0: contact 1 up, contact 2 down facets) and a
        # lower one: (c_p (-d_q) + c_q d_p) f <= r_p (-d_q) + r_q d_p.
        _nb_pair_coefficients(c1u, d2u, c2u, d1u, pair_cu, zero_u)
        _nb_pair_coefficients(c2d, d1d, c1d, d2d, pair_cd, zero_d)
        max_d1u, max_d2u = _nb_abs_max(d1u), _nb_abs_max(d2u)
        max_d1d, max_d2d = _nb_abs_max(d1d), _nb_abs_max(d2d)
        for t in range(s):
            sh = shift[i, t]
            m = m0[i, t]
            _nb_row_bounds(hz_up, g_up, ha1u[i, t], mu_i, sh, m, e1s[i], soft1[i], 1.0, False,
                           r1u)
            _nb_row_bounds(hz_down, g_down, ha1d[i, t], mu_i, sh, m, e1s[i], soft1[i], 1.0,
                           False, r1d)
            _nb_row_bounds(hz_up, g_up, ha2u[i, t], mu_i, sh, m, e2s[i], soft2[i], -1.0, True,
                           r2u)
            _nb_row_bounds(hz_down, g_down, ha2d[i, t], mu_i, sh, m, e2s[i], soft2[i], -1.0,
                           True, r2d)
            rz[0] = 0.0
            rz[1] = sh
            rz[2] = -sh
            for j in range(ne):
                rz[3 + j] = mu_i * gp * sh - ua1[i, t, j]
                rz[3 + ne + j] = -mu_i * gp * sh - ua2[i, t, j]
            r_ref = _nb_abs_max(rz)
            r_ref = _nb_nan_max(r_ref, _nb_abs_max(r1u) * max_d2u + _nb_abs_max(r2u) * max_d1u)
            r_ref = _nb_nan_max(r_ref, _nb_abs_max(r2d) * max_d1d + _nb_abs_max(r1d) * max_d2d)
            tolerance = -_VIOLATION_RELATIVE * r_ref
            lower = -math.inf
            upper = math.inf
            violated = False
            for j in range(nz):
                r = rz[j]
                if zero_z[j]:
                    violated = violated or r < tolerance
                elif cz[j] < 0.0:
                    lower = _nb_nan_max(lower, r / cz[j])
                elif cz[j] > 0.0:
                    upper = _nb_nan_min(upper, r / cz[j])
            lower, upper, violated = _nb_pair_bounds(r1u, d2u, r2u, d1u, pair_cu, zero_u,
                                                     tolerance, lower, upper, violated)
            lower, upper, violated = _nb_pair_bounds(r2d, d1d, r1d, d2d, pair_cd, zero_d,
                                                     tolerance, lower, upper, violated)
            lower = _nb_nan_max(lower, 0.0)
            if violated or lower > upper + INTERVAL_RELATIVE * max(abs(upper), 1e-300):
                f_min[i, t] = math.inf
                f_max[i, t] = math.inf
            else:
                f_min[i, t] = lower
                f_max[i, t] = _nb_nan_max(upper, lower)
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
    return force_interval(a_eq, b_eq, bounds, 2 * nv, scale)


def force_interval(a_eq, b_eq, bounds, column, scale):
    """
    Return (f_min, f_max) of a holding LP: the least and largest value of one variable.

    ``a_eq`` (r, c), ``b_eq`` (r,), ``bounds`` (c pairs): the equality-constrained LP in
    linprog's form; ``column``: the index of the force variable; ``scale``: newtons per unit
    of it. ``(inf, inf)`` when the LP is infeasible (no force holds); ``f_max`` inf when the
    force is unbounded above.
    """
    cost = np.zeros(a_eq.shape[1])
    cost[column] = 1.0
    low = linprog(cost, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method='highs')
    if low.status == 2:
        return math.inf, math.inf
    if low.status != 0:
        raise RuntimeError(f'linprog failed: {low.message}')
    high = linprog(-cost, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method='highs')
    f_max = math.inf if high.status == 3 else -high.fun * scale
    return low.fun * scale, f_max
