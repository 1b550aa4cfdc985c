"""
Grasp quality metrics over linearised contact wrench sets (Ferrari and Canny, 1992).

Every metric is ``metric(wrenches, contact_slices) -> float``: ``wrenches`` (w, 6) float64 the
stacked wrench sets of all contacts at unit normal force (``wrenches.soft_finger_wrenches``,
torques divided by the torque scale), ``contact_slices`` one ``slice`` (or index array) of rows
per contact (``wrenches.contact_slices``). ``epsilon_l1`` (hull of the union) and
``epsilon_linf`` (hull of the Minkowski sum) are the distance from the origin to the nearest
facet of the grasp wrench space, 0.0 when not force closure or not 6-D (qhull).
``metric_by_name`` looks one up. Definitions and cost: ``docs/grasp_quality.md``, "Quality
metrics".
"""

import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import ParameterError
import scipy.spatial

__all__ = ['METRICS', 'MAX_MINKOWSKI_POINTS', 'epsilon_l1', 'epsilon_linf', 'metric_by_name']

#: Largest explicit Minkowski sum the L-infinity metric's fallback builds (qhull time grows
#: fast with the number of points).
MAX_MINKOWSKI_POINTS = 20000


def _wrench_array(wrenches):
    """Return ``wrenches`` as a checked (w, 6) float64 array."""
    try:
        wrenches = np.asarray(wrenches, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f'wrenches must be a numeric (w, 6) array: {exc}') from None
    if wrenches.ndim != 2 or wrenches.shape[1] != 6:
        raise ParameterError(f'wrenches must have shape (w, 6), got {wrenches.shape}')
    if not np.all(np.isfinite(wrenches)):
        raise ParameterError('wrenches must be finite')
    return wrenches


def _contact_sets(wrenches, contact_slices):
    """Return the list of per-contact wrench arrays selected by ``contact_slices``."""
    if contact_slices is None:
        raise ParameterError(
            'contact_slices is required (one slice of rows per contact, '
            'wrenches.contact_slices gives them)')
    sets = []
    for item in contact_slices:
        if isinstance(item, slice):
            rows = wrenches[item]
        else:
            index = np.asarray(item)
            if index.ndim != 1 or not np.issubdtype(index.dtype, np.integer):
                raise ParameterError(
                    f'each contact slice must be a slice or a 1-D integer array, got {item!r}')
            if len(index) and (index.min() < -len(wrenches) or index.max() >= len(wrenches)):
                raise ParameterError(
                    f'contact rows {index.tolist()} out of range for {len(wrenches)} wrenches')
            rows = wrenches[index]
        if len(rows) == 0:
            raise ParameterError('every contact needs at least one wrench')
        sets.append(rows)
    if not sets:
        raise ParameterError('contact_slices must name at least one contact')
    return sets


def _epsilon_of_hull(points):
    """
    Return the Ferrari-Canny epsilon of the hull of ``points (w, 6)`` about the origin.

    The fast path (half the time of the exact hull on the planner's wrench sets, whose eight
    friction-edge wrenches per contact lie in one plane and make qhull's exact merging slow):
    qhull with joggled input ('QJ'); the facets nearest the origin are re-fitted exactly through
    their (unjoggled) vertices and kept when they are facets of the exact hull (every point on
    their inner side). Any such plane is at least epsilon from the origin (the ball of radius
    epsilon lies in the hull, hence on the plane's inner side), and the exact nearest facet is
    among them (its joggled triangles are the nearest facets up to the joggle, and one of them
    spans it), so their least distance is the exact epsilon. A joggled hull that leaves the
    origin outside by more than ``tolerances.QUALITY_JOGGLE_DECIDES_ABOVE`` is not force
    closure (0.0). Near the force-closure boundary, on degenerate sets, and whenever the re-fit
    does not confirm the joggled value (``tolerances.QUALITY_JOGGLE_*``), the exact hull
    decides (``_epsilon_of_exact_hull``).
    """
    if len(points) < 7:
        return 0.0
    try:
        hull = scipy.spatial.ConvexHull(points, qhull_options='QJ')
    except scipy.spatial.QhullError:
        return _epsilon_of_exact_hull(points)
    distance = -hull.equations[:, -1]
    joggled = float(distance.min())
    if joggled < -tolerances.QUALITY_JOGGLE_DECIDES_ABOVE:
        return 0.0  # the origin is outside the hull by far more than the joggle moved it
    if not joggled > tolerances.QUALITY_JOGGLE_DECIDES_ABOVE:
        return _epsilon_of_exact_hull(points)
    near = np.flatnonzero(distance <= joggled * (1.0 + tolerances.QUALITY_JOGGLE_BAND))
    vertices = points[hull.simplices[near]]
    # Plane n . x = t through six vertices: the null vector of [vertices, -1] (6 x 7).
    system = np.concatenate([vertices, -np.ones(vertices.shape[:2] + (1,))], axis=2)
    _, singular, vt = np.linalg.svd(system)
    normals, offsets = vt[:, -1, :6], vt[:, -1, 6]
    lengths = np.linalg.norm(normals, axis=1)
    spans = (singular[:, -1] > tolerances.QUALITY_FACET_TOLERANCE * singular[:, 0]) & (
        lengths > 0.0)
    lengths = np.where(spans, lengths, 1.0)
    normals = normals * (np.sign(offsets) / lengths)[:, None]
    offsets = np.abs(offsets) / lengths
    facets = spans & np.all(points @ normals.T - offsets <= tolerances.QUALITY_FACET_TOLERANCE,
                            axis=0)
    if not np.any(facets):
        return _epsilon_of_exact_hull(points)
    smallest = float(offsets[facets].min())
    if abs(smallest - joggled) > tolerances.QUALITY_JOGGLE_BAND * joggled:
        return _epsilon_of_exact_hull(points)
    return smallest


def _epsilon_of_exact_hull(points):
    """Return the epsilon of ``points (w, 6)`` from qhull's exact hull (default options)."""
    try:
        hull = scipy.spatial.ConvexHull(points)
    except scipy.spatial.QhullError:
        return 0.0  # degenerate: the wrenches span fewer than six dimensions
    # Facets n . x + c <= 0 inside, unit n: the origin's distance to a facet is -c.
    distance = -hull.equations[:, -1]
    smallest = float(distance.min())
    if smallest <= tolerances.QUALITY_INSIDE_TOLERANCE:
        return 0.0
    return smallest


def epsilon_l1(wrenches, contact_slices=None):
    """
    Return the L1 Ferrari-Canny epsilon: hull of the union of the contact wrench sets.

    Parameters
    ----------
    wrenches : (w, 6) float64
        Stacked contact wrenches at unit normal force, torques divided by the torque scale.
    contact_slices : sequence of slice or (r,) int arrays, optional
        Rows of each contact; the union uses every row named (all rows when None).

    Returns
    -------
    float
        Epsilon (dimensionless), 0.0 when not force closure.

    """
    wrenches = _wrench_array(wrenches)
    if contact_slices is not None:
        wrenches = np.concatenate(_contact_sets(wrenches, contact_slices))
    return _epsilon_of_hull(wrenches)


def epsilon_linf(wrenches, contact_slices=None):
    """
    Return the L-infinity Ferrari-Canny epsilon: hull of the Minkowski sum of the contact sets.

    Each contact pushes with a normal force anywhere in [0, 1], so its set is the hull ``P_i`` of
    its wrenches and the origin, and the grasp wrench space is ``P = P_1 + ... + P_k``. Rather
    than the hull of all ``prod(m_i + 1)`` sums (121 points in 6-D for two contacts of ten
    wrenches: about 30 ms in qhull), epsilon is taken from the polar of P,
    ``P* = {v : sum_i max(0, max_j v . w_ij) <= 1}``: epsilon = 1 / max |v| over P*, and the
    vertices of P* are the projections of the vertices of the lifted polytope
    ``{(v, s) : v . w_ij <= s_i, s_i >= 0, sum s_i <= 1}`` in 6 + k dimensions, one halfspace
    intersection (``scipy.spatial.HalfspaceIntersection``, about 4 ms). P* is bounded exactly
    when the grasp is force closure, which the L1 hull decides first (the union positively spans
    the wrench space if and only if the Minkowski sum contains the origin in its interior).

    Parameters
    ----------
    wrenches : (w, 6) float64
        Stacked contact wrenches at unit normal force, torques divided by the torque scale.
    contact_slices : sequence of slice or (r,) int arrays
        Rows of each contact. Required: the default None (the metrics' shared signature)
        raises ParameterError, since the Minkowski sum needs to know the contacts.

    Returns
    -------
    float
        Epsilon (dimensionless), 0.0 when not force closure.

    """
    wrenches = _wrench_array(wrenches)
    sets = _contact_sets(wrenches, contact_slices)
    if _epsilon_of_hull(np.concatenate(sets)) <= 0.0:
        return 0.0
    k = len(sets)
    dim = 6 + k
    blocks = []
    for i, rows in enumerate(sets):
        block = np.zeros((len(rows), dim + 1))
        block[:, :6] = rows
        block[:, 6 + i] = -1.0  # v . w_ij - s_i <= 0
        blocks.append(block)
    nonneg = np.zeros((k, dim + 1))
    nonneg[np.arange(k), 6 + np.arange(k)] = -1.0  # -s_i <= 0
    budget = np.zeros((1, dim + 1))
    budget[0, 6:dim] = 1.0
    budget[0, dim] = -1.0  # sum s_i - 1 <= 0
    halfspaces = np.vstack(blocks + [nonneg, budget])
    interior = np.zeros(dim)
    interior[6:] = 1.0 / (k + 1)
    try:
        polar = scipy.spatial.HalfspaceIntersection(halfspaces, interior)
    except scipy.spatial.QhullError:
        return _epsilon_linf_minkowski(sets)
    reach = float(np.max(np.linalg.norm(polar.intersections[:, :6], axis=1)))
    if not np.isfinite(reach) or reach <= 0.0:
        return _epsilon_linf_minkowski(sets)
    value = 1.0 / reach
    return value if value > tolerances.QUALITY_INSIDE_TOLERANCE else 0.0


def _epsilon_linf_minkowski(sets):
    """Return the L-infinity epsilon from the hull of the explicit Minkowski sum (fallback)."""
    count = int(np.prod([len(s) + 1 for s in sets]))
    if count > MAX_MINKOWSKI_POINTS:
        raise ParameterError(
            f'the Minkowski sum of {len(sets)} contact sets has {count} points, more than '
            f'{MAX_MINKOWSKI_POINTS}: use fewer friction edges or the l1 metric')
    sets = [np.vstack([np.zeros((1, 6)), s]) for s in sets]
    total = sets[0]
    for other in sets[1:]:
        total = (total[:, None, :] + other[None, :, :]).reshape(-1, 6)
    return _epsilon_of_hull(total)


#: Metrics by name (the planner's ``metric`` parameter).
METRICS = {'l1': epsilon_l1, 'linf': epsilon_linf}


def metric_by_name(name):
    """Return the metric function called ``name`` (``'l1'`` or ``'linf'``)."""
    try:
        return METRICS[name]
    except (KeyError, TypeError):
        raise ParameterError(
            f'unknown quality metric {name!r}; choose one of {sorted(METRICS)}') from None
