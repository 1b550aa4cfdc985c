"""
Hierarchical face clustering (Garland, Willmott and Heckbert 2001) with plane and quadric fits.

``greedy_clustering`` contracts the dual edge of least merge cost until the cost exceeds a
ceiling and records every merge in a :class:`MergeTree`, which can be cut at any tolerance up
to the ceiling. A merge costs the larger of the two parts' mean squared distances to the
union's best fit (quadric unless a plane pair, else plane), computed in the union's own frame
(``merge_costs``), so the order follows the surface, not the mesh's axes. Unions
whose normals face two opposite ways (thin plates) are never merged. The loop is a numba
kernel (merge costs from ``merge_costs``, whose moment translations are unrolled); it checks
``deadline`` every ``DEADLINE_TICKS`` steps and raises ``PlanningTimeout``.
Merge order, costs, shortcuts and measurements: ``docs/decomposition.md``, "Hierarchical face
clustering".
"""

import dataclasses
import math
import time

import numba
import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.decomposition.merge_costs import COST_FLOOR, COST_STEPS  # noqa: F401
from quadgrasp_core.decomposition.merge_costs import cost_scratch, merge_cost, merge_into
from quadgrasp_core.decomposition.merge_costs import MIN_QUADRIC_FACES  # noqa: F401
from quadgrasp_core.decomposition.merge_costs import spread
from quadgrasp_core.decomposition.translation import nb_shift_moments
from quadgrasp_core.errors import check_deadline, deadline_end, ParameterError
from quadgrasp_core.errors import PlanningTimeout

# Lazy mode refreshes every stale merge cost when the least cost passes the tolerance, and
# each factor SWEEP_FACTOR (in RMS distance) below and above it, from SWEEP_LEVELS_BELOW
# factors below up to the ceiling. 6 levels below: scans cost 2-2.5 solves per face (12
# levels: 3, the same partitions of the test objects and of shapes.elliptic_bottle); 4
# levels: 1.3-1.8, but other regions on shapes.elliptic_bottle (its neck).
SWEEP_FACTOR = 2.0
SWEEP_LEVELS_BELOW = 6

# Faces whose moments are moved to their centroids between two deadline checks (about 20 ms)
CENTRE_DEADLINE_FACES = 8192

# Merge-cost evaluations and heap steps between two reads of the clock (about 1 ms of work;
# one read costs about 2 us).
DEADLINE_TICKS = 256


@dataclasses.dataclass(frozen=True, eq=False)
class MergeTree:
    """
    The merge hierarchy of a greedy clustering.

    Leaves 0..n_leaves-1 are faces; merge k creates node ``n_leaves + k`` from nodes
    ``left[k]`` and ``right[k]`` at cost ``cost[k]``.

    Attributes
    ----------
    n_leaves : int, number of faces
    left, right : (k,) int64, merged node ids
    cost : (k,) float64, merge costs as RMS distance relative to the object's bounding-box
        diagonal (dimensionless), in the order the merges were made (not monotone)
    ceiling : float, the clustering stopped when the least cost exceeded this value (same
        units); :meth:`cut` works for any tolerance up to it. A cut is where this run of the
        clustering would have stopped; in the exact order that is what a fresh run with that
        tolerance gives; in the lazy order the refresh ladder is built around the run's
        tolerance, so a fresh run at another tolerance can differ on a few merges
    solves : int, number of 9x9 eigen-solves made
    evaluations : int, number of merge costs evaluated

    """

    n_leaves: int
    left: np.ndarray
    right: np.ndarray
    cost: np.ndarray
    ceiling: float
    solves: int = 0
    evaluations: int = 0

    @property
    def n_merges(self):
        """Return the number of recorded merges."""
        return int(len(self.cost))

    def merges_below(self, tolerance):
        """Return how many merges greedy clustering makes before a cost exceeds tolerance."""
        tol = float(tolerance)
        if not np.isfinite(tol) or tol < 0.0:
            raise ParameterError(f'tolerance must be finite and >= 0, got {tolerance}')
        if tol > self.ceiling * (1.0 + 1e-12):
            raise ParameterError(
                f'tolerance {tol:g} is above the ceiling {self.ceiling:g} this hierarchy was '
                f'built to; decompose again with a larger hierarchy_factor')
        over = np.flatnonzero(self.cost > tol)
        return int(over[0]) if len(over) else self.n_merges

    def cut(self, tolerance):
        """
        Return face labels after greedy clustering stops at a tolerance.

        Parameters
        ----------
        tolerance : float, RMS fit distance relative to the bounding-box diagonal, at most
            ``ceiling``

        Returns
        -------
        (n_leaves,) int64 cluster ids 0..R-1, numbered in order of each cluster's first face.

        """
        k = self.merges_below(tolerance)
        return _cut(self.n_leaves, self.left[:k], self.right[:k])


@numba.njit(cache=True, nogil=True)
def _cut(n_leaves, left, right):
    k = left.shape[0]
    parent = np.arange(n_leaves + k)
    for i in range(k):
        parent[left[i]] = n_leaves + i
        parent[right[i]] = n_leaves + i
    labels = np.empty(n_leaves, dtype=np.int64)
    root_label = np.full(n_leaves + k, -1, dtype=np.int64)
    n = 0
    for f in range(n_leaves):
        r = f
        while parent[r] != r:
            r = parent[r]
        # path compression
        x = f
        while parent[x] != r:
            nx = parent[x]
            parent[x] = r
            x = nx
        if root_label[r] < 0:
            root_label[r] = n
            n += 1
        labels[f] = root_label[r]
    return labels


# ---------------------------------------------------------------------------------------------
# indexed binary min-heap over edge ids, keyed by (cost[e], e)


@numba.njit(cache=True, nogil=True, inline='always')
def _less(cost, a, b):
    ca = cost[a]
    cb = cost[b]
    return ca < cb or (ca == cb and a < b)


@numba.njit(cache=True, nogil=True, inline='always')
def _place(heap, pos, i, e):
    heap[i] = e
    pos[e] = i


@numba.njit(cache=True, nogil=True)
def _sift_up(heap, pos, cost, i):
    e = heap[i]
    while i > 0:
        p = (i - 1) >> 1
        q = heap[p]
        if not _less(cost, e, q):
            break
        _place(heap, pos, i, q)
        i = p
    _place(heap, pos, i, e)


@numba.njit(cache=True, nogil=True)
def _sift_down(heap, pos, cost, i, n):
    e = heap[i]
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and _less(cost, heap[c + 1], heap[c]):
            c += 1
        q = heap[c]
        if not _less(cost, q, e):
            break
        _place(heap, pos, i, q)
        i = c
    _place(heap, pos, i, e)


@numba.njit(cache=True, nogil=True)
def _heap_update(heap, pos, cost, e, n):
    i = pos[e]
    if i > 0 and _less(cost, e, heap[(i - 1) >> 1]):
        _sift_up(heap, pos, cost, i)
    else:
        _sift_down(heap, pos, cost, i, n)


@numba.njit(cache=True, nogil=True)
def _heap_remove(heap, pos, cost, e, n):
    """Remove edge e; return the new heap size."""
    i = pos[e]
    pos[e] = -1
    n -= 1
    if i == n:
        return n
    last = heap[n]
    _place(heap, pos, i, last)
    _heap_update(heap, pos, cost, last, n)
    return n


@numba.njit(cache=True)
def _past(end):
    """
    Return True when ``time.perf_counter()`` is past ``end`` (read in object mode).

    Not ``nogil``: the object-mode block takes the GIL for the 2 us of the read (numba warns
    on a nogil function with one); the nogil loop that calls it keeps running without it.
    """
    if end == np.inf:
        return False
    with numba.objmode(now='float64'):
        now = time.perf_counter()
    return now > end


@numba.njit(cache=True, nogil=True)
def _greedy(face_mom, face_cen, adjacency, ceiling, plane_skip, plane_pair, lazy, levels,
            sides, end):
    m = face_mom.shape[0]
    n_e = adjacency.shape[0]
    # moments about each cluster's centroid, and the centroids: merged in place (the caller
    # passes copies unless they may be overwritten)
    mom = face_mom
    cen = face_cen
    eu = adjacency[:, 0].copy()
    ev = adjacency[:, 1].copy()
    alive = np.ones(n_e, dtype=np.bool_)
    nxt = np.full(2 * n_e, -1, dtype=np.int64)
    head = np.full(m, -1, dtype=np.int64)
    for e in range(n_e):
        s = 2 * e
        nxt[s] = head[eu[e]]
        head[eu[e]] = s
        s = 2 * e + 1
        nxt[s] = head[ev[e]]
        head[ev[e]] = s
    node = np.arange(m)
    nfaces = np.ones(m, dtype=np.int64)
    vec = _starts(mom, cen)
    evec = np.empty((n_e, 9))
    cost = np.empty(n_e)
    scratch = cost_scratch()
    g = np.empty(3)
    offset = np.empty(3)
    work_a = np.empty(35)
    work_b = np.empty(35)
    counters = np.zeros(4, dtype=np.int64)
    version = np.zeros(m, dtype=np.int64)
    ver_u = np.zeros(n_e, dtype=np.int64)
    ver_v = np.zeros(n_e, dtype=np.int64)
    left = np.empty(max(m - 1, 0), dtype=np.int64)
    right = np.empty(max(m - 1, 0), dtype=np.int64)
    mcost = np.empty(max(m - 1, 0))
    tick = 0
    for e in range(n_e):
        tick += 1
        if tick >= DEADLINE_TICKS:
            tick = 0
            if _past(end):
                return left[:0].copy(), right[:0].copy(), mcost[:0].copy(), counters, True
        cost[e] = merge_cost(mom, cen, nfaces, vec, eu[e], ev[e], evec[e], scratch,
                             plane_skip, plane_pair, counters, sides)
    heap = np.arange(n_e)
    pos = np.arange(n_e)
    n_heap = n_e
    for i in range((n_e >> 1) - 1, -1, -1):
        _sift_down(heap, pos, cost, i, n_heap)
    mark = np.full(m, -1, dtype=np.int64)
    nm = 0
    level = 0
    timed_out = False
    while n_heap > 0 and not timed_out:
        tick += 1
        if tick >= DEADLINE_TICKS:
            tick = 0
            if _past(end):
                timed_out = True
                break
        e = heap[0]
        c = cost[e]
        if lazy and level < levels.shape[0] and c > levels[level]:
            # before the least key passes a level, refresh every stale key (a stale key can
            # overestimate), so that no merge cheaper than the level is left behind
            for e2 in range(n_e):
                if alive[e2] and (ver_u[e2] != version[eu[e2]] or ver_v[e2] != version[ev[e2]]):
                    tick += 1
                    if tick >= DEADLINE_TICKS:
                        tick = 0
                        if _past(end):
                            timed_out = True
                            break
                    counters[3] += 1
                    cost[e2] = merge_cost(mom, cen, nfaces, vec, eu[e2], ev[e2], evec[e2],
                                          scratch, plane_skip, plane_pair, counters, sides)
                    ver_u[e2] = version[eu[e2]]
                    ver_v[e2] = version[ev[e2]]
                    _heap_update(heap, pos, cost, e2, n_heap)
            level += 1
            continue
        if c > ceiling:
            break
        if lazy and (ver_u[e] != version[eu[e]] or ver_v[e] != version[ev[e]]):
            # stale cost: re-evaluate and let the heap decide again
            counters[3] += 1
            cost[e] = merge_cost(mom, cen, nfaces, vec, eu[e], ev[e], evec[e], scratch,
                                 plane_skip, plane_pair, counters, sides)
            ver_u[e] = version[eu[e]]
            ver_v[e] = version[ev[e]]
            _heap_update(heap, pos, cost, e, n_heap)
            continue
        n_heap = _heap_remove(heap, pos, cost, e, n_heap)
        alive[e] = False
        a = eu[e]
        b = ev[e]
        if nfaces[b] > nfaces[a]:
            a, b = b, a
        left[nm] = node[a]
        right[nm] = node[b]
        mcost[nm] = c
        node[a] = m + nm
        nm += 1
        merge_into(mom, cen, a, b, g, offset, work_a, work_b)
        nfaces[a] += nfaces[b]
        for k in range(10):
            sides[a, k] += sides[b, k]
        version[a] = nm  # unique per merge, so relabelled edges read stale
        for k in range(9):
            vec[a, k] = evec[e, k]
        # move b's incidences to a
        s = head[b]
        last = -1
        while s != -1:
            e2 = s >> 1
            if s & 1:
                ev[e2] = a
            else:
                eu[e2] = a
            last = s
            s = nxt[s]
        if last != -1:
            nxt[last] = head[a]
            head[a] = head[b]
        head[b] = -1
        # walk a's incidences: drop dead edges, self loops and duplicates; re-cost the rest
        stamp = nm
        prev = -1
        s = head[a]
        while s != -1:
            e2 = s >> 1
            s_next = nxt[s]
            remove = False
            if not alive[e2]:
                remove = True
            else:
                o = ev[e2] if (s & 1) == 0 else eu[e2]
                if o == a or mark[o] == stamp:
                    alive[e2] = False
                    n_heap = _heap_remove(heap, pos, cost, e2, n_heap)
                    remove = True
                else:
                    mark[o] = stamp
                    if not lazy:
                        cost[e2] = merge_cost(mom, cen, nfaces, vec, a, o, evec[e2], scratch,
                                              plane_skip, plane_pair, counters, sides)
                        _heap_update(heap, pos, cost, e2, n_heap)
            if remove:
                if prev == -1:
                    head[a] = s_next
                else:
                    nxt[prev] = s_next
            else:
                prev = s
            s = s_next
    return left[:nm].copy(), right[:nm].copy(), mcost[:nm].copy(), counters, timed_out


def greedy_clustering(face_moments, adjacency, ceiling, plane_skip=0.0,
                      plane_pair=tolerances.PLANE_PAIR_ADJUGATE, lazy=True,
                      overwrite=False, sweep_at=None, face_normals=None,
                      plate_line=tolerances.PLATE_NORMAL_LINE,
                      plate_side=tolerances.PLATE_SIDE_FRACTION, deadline=None,
                      centroids=None):
    """
    Cluster faces greedily by quadric fit error and return the merge hierarchy.

    Parameters
    ----------
    face_moments : (m, 35) float64, per-face moments in the object's normalised frame
        (unit diagonal), each about the point ``centroids`` gives (default: the frame's
        origin), see :func:`decomposition.moments.face_moments` and
        :func:`decomposition.moments.clean_local_face_moments`
    adjacency
        (e, 2) int64, pairs of adjacent faces (dual graph edges)
    ceiling : float, stop when the least merge cost (RMS distance relative to the diagonal)
        exceeds this value
    plane_skip : float, RMS relative distance under which a union's plane fit is taken
        without solving for the quadric (0 disables the shortcut)
    plane_pair
        Float, plane-pair rejection threshold (:data:`tolerances.PLANE_PAIR_ADJUGATE`)
    lazy : bool, re-evaluate a cost only when its edge reaches the top of the heap, with a
        refresh of all stale costs at each sweep level (see the module docstring); False:
        Garland's exact greedy order (every edge of a merged cluster re-costed at once)
    overwrite : bool, let the clustering sum cluster moments into ``face_moments`` in place
        (saves 280 bytes per face); the array's contents are then undefined afterwards
    sweep_at : float or None, the tolerance (RMS, relative) the sweep levels are built
        around: it and factors of SWEEP_FACTOR below (SWEEP_LEVELS_BELOW of them) and above
        it up to the ceiling; None: the ceiling
    face_normals : (m, 3) float64 or None, each face's outward normal times its area (any
        length unit squared; only directions and ratios matter). Given, two clusters are never
        merged when their union covers both sides of a thin plate: its normals lie mostly
        along one line (the largest eigenvalue of their area-weighted second moment at least
        ``plate_line`` of the area) and at least ``plate_side`` of the area faces each way.
        A flat ellipsoid or hyperboloid fits both sides of a blade within the tolerance; it
        is a plane pair in effect, which the paper rejects. None: no such test
    plate_line, plate_side : float, thresholds of that test
        (:data:`tolerances.PLATE_NORMAL_LINE`, :data:`tolerances.PLATE_SIDE_FRACTION`)
    centroids : (m, 3) float64 or None, the faces' area centroids in the normalised frame,
        about which ``face_moments`` are taken (the accurate input: moments about a far
        origin lose the digits a small cluster's fit needs); None: the moments are about the
        origin and are moved to the centroids here
    deadline : float or object with ``check(stage)`` and ``end``, optional
        Absolute ``time.perf_counter()`` seconds (or a deadline object, see
        ``errors.check_deadline``) read every ``DEADLINE_TICKS`` steps of the loop; None: the
        thread's ambient deadline, if any, else no limit

    Returns
    -------
    MergeTree

    Raises
    ------
    PlanningTimeout
        The deadline passed during the clustering.

    """
    mom = np.ascontiguousarray(face_moments, dtype=np.float64)
    if mom is face_moments and not overwrite:
        mom = mom.copy()
    adj = np.ascontiguousarray(adjacency, dtype=np.int64).reshape(-1, 2)
    if mom.ndim != 2 or mom.shape[1] != 35:
        raise ParameterError(f'face_moments must have shape (m, 35), got {mom.shape}')
    if not np.all(np.isfinite(mom)):
        raise ParameterError('face_moments must be finite (moments of a cleaned mesh)')
    if len(adj) and (adj.min() < 0 or adj.max() >= len(mom)):
        raise ParameterError(
            f'adjacency indices must be in 0..{len(mom) - 1} (one row of face_moments per '
            f'face), got {adj.min()}..{adj.max()}')
    ceil = float(ceiling)
    if not np.isfinite(ceil) or ceil < 0.0:
        raise ParameterError(f'ceiling must be finite and >= 0, got {ceiling}')
    if sweep_at is not None and not (np.isfinite(float(sweep_at)) and float(sweep_at) > 0.0):
        raise ParameterError(f'sweep_at must be None or finite and > 0, got {sweep_at!r}')
    tol = ceil if sweep_at is None else min(float(sweep_at), ceil)
    levels = [tol * SWEEP_FACTOR ** k for k in range(-SWEEP_LEVELS_BELOW, 1)]
    # (a ceiling of 0 gives the single level 0: no merge but of exactly fitting clusters)
    while 0.0 < levels[-1] * SWEEP_FACTOR <= ceil:
        levels.append(levels[-1] * SWEEP_FACTOR)
    levels = np.array(sorted(set(levels + [ceil])), dtype=np.float64) ** 2
    # rows: area-weighted normal sum (3), area and normal second moments (6) of every cluster;
    # the last row holds the thresholds
    sides = np.zeros((len(mom) + 1, 10), dtype=np.float64)
    if face_normals is not None:
        normals = np.asarray(face_normals, dtype=np.float64)
        if normals.shape != (len(mom), 3) or not np.all(np.isfinite(normals)):
            raise ParameterError(f'face_normals must be a finite ({len(mom)}, 3) array (one '
                                 f'area-weighted normal per face), got shape {normals.shape}')
        if not (0.0 < float(plate_line) <= 1.0 and 0.0 < float(plate_side) <= 0.5):
            raise ParameterError(f'plate_line must be in (0, 1] and plate_side in (0, 0.5], '
                                 f'got {plate_line!r}, {plate_side!r}')
        area = np.linalg.norm(normals, axis=1)
        unit = normals / np.where(area > 0.0, area, 1.0)[:, None]
        sides[:-1, :3] = normals
        sides[:-1, 3] = area
        for k, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0))):
            sides[:-1, 4 + k] = area * unit[:, i] * unit[:, j]
        sides[-1, 0] = float(plate_line)
        sides[-1, 1] = float(plate_side)
    if not np.all(mom[:, 0] > 0.0):
        raise ParameterError('every face must have an area > 0 (moment 0)')
    if centroids is None:
        cen = np.empty((len(mom), 3))
        for lo in range(0, len(mom), CENTRE_DEADLINE_FACES):
            check_deadline(deadline, 'clustering the faces')
            cen[lo:lo + CENTRE_DEADLINE_FACES] = _centre(mom[lo:lo + CENTRE_DEADLINE_FACES])
    else:
        cen = np.array(centroids, dtype=np.float64, order='C')
        if cen.shape != (len(mom), 3) or not np.all(np.isfinite(cen)):
            raise ParameterError(f'centroids must be a finite ({len(mom)}, 3) array (one per '
                                 f'face), got shape {cen.shape}')
    check_deadline(deadline, 'clustering the faces')
    left, right, cost, counters, timed_out = _greedy(
        mom, cen, adj, ceil * ceil, float(plane_skip) ** 2, float(plane_pair), bool(lazy), levels,
        sides, deadline_end(deadline))
    if timed_out:
        check_deadline(deadline, 'clustering the faces')
        raise PlanningTimeout('the time budget ran out during clustering the faces')
    return MergeTree(n_leaves=len(mom), left=left, right=right, cost=np.sqrt(cost),
                     ceiling=ceil, solves=int(counters[1]), evaluations=int(counters[0]))


@numba.njit(cache=True, nogil=True)
def _centre(mom):
    """Move moments about the origin (m, 35) to their centroids in place; return them (m, 3)."""
    cen = np.empty((mom.shape[0], 3))
    out = np.empty(35)
    for f in range(mom.shape[0]):
        for d in range(3):
            cen[f, d] = mom[f, 1 + d] / mom[f, 0]  # rows 1-3: x, y, z
        nb_shift_moments(mom[f], cen[f], 1.0, out)
        for k in range(35):
            mom[f, k] = out[k]
    return cen


@numba.njit(cache=True, nogil=True)
def _starts(mom, cen):
    """
    Return every face's first quadric (m, 9), each in its own frame (centred, RMS radius 1).

    The sphere about the area centroid G of all faces, ``|x - G|^2``: in the frame of face f
    (centroid c, radius r) it is ``r^2 |y|^2 + 2 r (c - G) . y + const``. It turns with the
    mesh, and near a small face it is nearly the face's plane, which is where the solve of the
    face's first merges starts (a sphere about the face itself would be far from it).
    """
    m = mom.shape[0]
    centre = np.zeros(3)
    area = 0.0
    for f in range(m):
        area += mom[f, 0]
        for d in range(3):
            centre[d] += mom[f, 0] * cen[f, d]
    if area > 0.0:
        for d in range(3):
            centre[d] /= area
    vec = np.zeros((m, 9))
    for f in range(m):
        r = math.sqrt(spread(mom[f]) / mom[f, 0])
        vec[f, 0] = 1.0
        vec[f, 1] = 1.0
        vec[f, 2] = 1.0
        if r > 0.0:
            for d in range(3):
                vec[f, 6 + d] = 2.0 * (cen[f, d] - centre[d]) / r
    return vec
