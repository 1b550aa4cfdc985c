"""
The box cull of the collision checks: a two-level chunk hierarchy of a mesh and its kernels.

``cull_hierarchy`` orders a mesh's faces by the Morton code of their bounds and groups them in
chunks and groups of chunks; ``box_cull`` walks it for one oriented box (a vertex inside, or
the faces near enough for fcl to decide), ``boxes_cull`` for the boxes of many poses in one
call, ``near_submesh`` the mesh of the faces a cull leaves, ``box_cull_reference`` by brute
force (for tests and benchmarks). The callers are ``collision.ObjectGeometry``'s box queries;
model and bounds: ``docs/collision.md``.
"""

import numba
import numpy as np
from quadgrasp_core import tolerances

# Faces per chunk of the box cull's hierarchy (the last chunk may have fewer): small enough that
# a chunk near a box edge costs few outcodes, large enough that a query tests few bounds.
CULL_CHUNK_FACES = 32
# Chunks per group, the hierarchy's upper level: a 16k-face scan has 512 chunks in 32 groups.
CULL_GROUP_CHUNKS = 16
# Bits per axis of the quantised face bounds' centres whose Morton codes order the faces (3 x 10
# bits: cells of 1/1024 of the mesh's largest extent, far finer than a chunk; ``_spread_bits``
# takes at most 10).
CULL_MORTON_BITS = 10
# A vertex's outcode before it is computed (real outcodes are at most 0b111111).
_CODE_UNKNOWN = 255
# Largest round-off margin (m) of the cull's bounds tests: beyond it (coordinates or axes near
# 1e292, where the outcode products can overflow) the bounds decide nothing, the outcodes do.
_MARGIN_LIMIT = 1e280


def cull_hierarchy(vertices, faces):
    """
    Return the chunk hierarchy of a triangle mesh that ``box_cull`` walks (see the module).

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Mesh vertices (only those of some face, ``ObjectGeometry._cull_vertices``).
    faces : (m, 3) int32
        Vertex indices of the triangles.

    Returns
    -------
    tuple
        ``sorted_faces (m, 3) int32``, the faces in Morton order of their bounds' centres;
        ``order (m,) int64``, the original index of each sorted face;
        ``chunk_bounds (c, 2, 3) float64`` metres, centre and half extents of the axis-aligned
        bounding box of the vertices of each run of ``CULL_CHUNK_FACES`` sorted faces;
        ``group_bounds (g, 2, 3) float64`` metres, the same over each run of
        ``CULL_GROUP_CHUNKS`` chunks; ``margin`` float, metres, the round-off margin per unit
        1-norm of a box axis, without the box centre's part:
        ``tolerances.CULL_ROUNDOFF_RELATIVE`` times the largest coordinate magnitude of the
        vertices; ``roundoff`` float, ``tolerances.CULL_ROUNDOFF_RELATIVE``, and ``floor``
        float, metres, ``tolerances.CULL_ROUNDOFF_ABSOLUTE`` (arguments of the cached kernel,
        not constants compiled into it: the cache does not see a change of another module).

    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.ascontiguousarray(faces, dtype=np.int32).reshape(-1, 3)
    m = len(faces)
    roundoff = float(tolerances.CULL_ROUNDOFF_RELATIVE)
    floor = float(tolerances.CULL_ROUNDOFF_ABSOLUTE)
    if m == 0:
        empty = np.empty((0, 2, 3))
        return faces, np.empty(0, dtype=np.int64), empty, empty, 0.0, roundoff, floor
    # (np.take and per-column reductions: several times faster than fancy indexing and axis
    # reductions of (m, 3) arrays, which took most of the build's time.)
    corners = np.take(vertices, faces, axis=0)
    face_low = np.minimum(np.minimum(corners[:, 0], corners[:, 1]), corners[:, 2])
    face_high = np.maximum(np.maximum(corners[:, 0], corners[:, 1]), corners[:, 2])
    # Centres of the faces' bounds on a cubic grid over the mesh, ordered by their Morton codes
    # (any order gives the same cull; this one makes the chunks compact).
    middle = 0.5 * (face_low + face_high)
    low = np.array([middle[:, k].min() for k in range(3)])
    extent = max(float(middle[:, k].max() - low[k]) for k in range(3))
    cells = (1 << CULL_MORTON_BITS) - 1
    scaled = (middle - low) * (cells / extent) if extent > 0.0 else np.zeros_like(middle)
    cell = np.clip(scaled, 0, cells).astype(np.uint32)
    morton = (_spread_bits(cell[:, 0]) | (_spread_bits(cell[:, 1]) << np.uint32(1))
              | (_spread_bits(cell[:, 2]) << np.uint32(2)))
    order = np.argsort(morton).astype(np.int64)
    chunk_low, chunk_high = _run_bounds(np.take(face_low, order, axis=0),
                                        np.take(face_high, order, axis=0), CULL_CHUNK_FACES)
    group_low, group_high = _run_bounds(chunk_low, chunk_high, CULL_GROUP_CHUNKS)
    margin = roundoff * float(np.abs(vertices).max())
    return (np.take(faces, order, axis=0), order, _centre_half(chunk_low, chunk_high),
            _centre_half(group_low, group_high), margin, roundoff, floor)


def _spread_bits(cell):
    """
    Return the 10-bit integers ``cell`` (k,) uint32 with two zero bits after each bit.

    Bit i moves to bit 3 i, so that three spread coordinates, shifted by 0, 1 and 2, OR to
    their Morton code.
    """
    cell = cell & np.uint32(0x3FF)
    cell = (cell | (cell << np.uint32(16))) & np.uint32(0x030000FF)
    cell = (cell | (cell << np.uint32(8))) & np.uint32(0x0300F00F)
    cell = (cell | (cell << np.uint32(4))) & np.uint32(0x030C30C3)
    return (cell | (cell << np.uint32(2))) & np.uint32(0x09249249)


def _run_bounds(low, high, run):
    """
    Return the least ``low`` and greatest ``high`` over consecutive runs of ``run`` rows.

    ``low`` and ``high`` (r, 3) float64, metres, r > 0; returns two (k, 3) float64 arrays,
    metres, k = ceil(r / run), the last run taking the rows left over.
    """
    starts = np.arange(0, len(low), run)
    return np.minimum.reduceat(low, starts, axis=0), np.maximum.reduceat(high, starts, axis=0)


def _centre_half(low, high):
    """Return the centres and half extents (k, 2, 3) float64 of the bounds (k, 3) low, high."""
    return np.ascontiguousarray(np.stack([0.5 * (low + high), 0.5 * (high - low)], axis=1))


@numba.njit(cache=True, nogil=True, inline='always')
def _outcode(vertices, i, centre, rotation, half):
    """
    Return the outcode of vertex ``i`` against the six face planes of the box.

    Bit ``1 << k``: the vertex lies below ``-half_k`` on box axis k; else bit ``8 << k``:
    above ``half_k``. ``vertices`` (n, 3) float64 metres; box as in ``box_cull``. The
    arithmetic both culls share (``box_cull`` and the brute-force ``box_cull_reference``).
    """
    bits = 0
    for k in range(3):
        value = ((vertices[i, 0] - centre[0]) * rotation[0, k]
                 + (vertices[i, 1] - centre[1]) * rotation[1, k]
                 + (vertices[i, 2] - centre[2]) * rotation[2, k])
        if value < -half[k]:
            bits |= 1 << k
        elif value > half[k]:
            bits |= 8 << k
    return bits


@numba.njit(cache=True, nogil=True, inline='always')
def _bounds_verdict(bounds, centre, rotation, half, margin):
    """
    Return 1 when ``bounds`` lie beyond one face plane of the box, 2 inside it, else 0.

    ``bounds`` (2, 3) float64 metres, centre and half extents of an axis-aligned box;
    ``margin`` (3,) float64 metres per box axis, covers the round-off (see ``box_cull``).
    NaN anywhere: 0.
    """
    inside = True
    for k in range(3):
        middle = ((bounds[0, 0] - centre[0]) * rotation[0, k]
                  + (bounds[0, 1] - centre[1]) * rotation[1, k]
                  + (bounds[0, 2] - centre[2]) * rotation[2, k])
        reach = (bounds[1, 0] * abs(rotation[0, k]) + bounds[1, 1] * abs(rotation[1, k])
                 + bounds[1, 2] * abs(rotation[2, k]) + margin[k])
        # Above: value > half_k and not below -half_k (abs: a negative half extent).
        if middle - reach > abs(half[k]) or middle + reach < -half[k]:
            return 1
        if not abs(middle) + reach <= half[k]:
            inside = False
    return 2 if inside else 0


@numba.njit(cache=True, nogil=True)
def box_cull(vertices, faces, order, chunk_bounds, group_bounds, margin, roundoff, floor,
             centre, rotation, half):
    """
    Return ``(inside, near)`` of an oriented box against a triangle mesh (exact cull).

    ``inside``: a vertex (of some face) lies in the closed box. Otherwise ``near`` (k,) int64,
    ascending: the original indices of the triangles not entirely beyond one face plane of the
    box (the only ones that can meet it). The mesh arguments are those of ``cull_hierarchy``;
    ``centre`` (3,) float64 metres, ``rotation`` (3, 3) float64 the box axes as columns,
    ``half`` (3,) float64 metres the half extents.

    Same result as the brute-force cull, which computes the outcode (``_outcode``) of every
    vertex and returns inside when one is 0, else the faces whose three outcodes AND to 0:

    - The value of a vertex v on box axis k is ``(v - c) . r_k``. A bounds box with centre
      ``m`` and half extents ``e`` (from the least and greatest coordinates of its vertices)
      puts it within ``(m - c) . r_k +- sum_j e_j |r_jk|``. The rounding of that interval
      (``m`` and ``e`` included) and of the vertex's value as the brute force computes it is
      below 20 units of round-off (2^-53) of ``(A + C) sum_j |r_jk|``, A and C the largest
      coordinate magnitudes of the mesh and of ``c``, far inside the margin
      ``tolerances.CULL_ROUNDOFF_RELATIVE`` times that (plus
      ``tolerances.CULL_ROUNDOFF_ABSOLUTE`` for products that underflow).
    - So when the widened interval lies above ``|half_k|``, every vertex of the bounds has
      a rounded value above ``half_k`` and not below ``-half_k``: outcode bit 8 << k; when it
      lies below ``-half_k``, bit 1 << k. Then the AND of each of its faces has that bit, no
      vertex has outcode 0, none of its faces is near, and skipping the bounds changes
      nothing. When the widened intervals lie within ``[-half_k, half_k]`` on all three axes,
      each of its vertices (there is one: every chunk has a face) has outcode 0, and the
      brute force answers inside too.
    - Every other chunk's faces get the outcodes of their vertices, with the brute force's
      arithmetic; an outcode 0 answers inside (the brute force would find that vertex), else a
      face is near when its three outcodes AND to 0, as in the brute force.
    - Every vertex belongs to a face, hence to a chunk: when no chunk answers inside, no vertex
      has outcode 0, and the near faces are the brute force's set, sorted by original index.
    - A NaN in the box, or a margin above ``_MARGIN_LIMIT`` (then infinite), makes the
      verdicts 0 (or 2 when all three half extents are infinite, and every outcode is 0) and
      leaves the decision to the outcodes.
    """
    n_chunks = chunk_bounds.shape[0]
    n_faces = faces.shape[0]
    empty = np.empty(0, dtype=np.int64)
    per_axis = margin + roundoff * max(abs(centre[0]), abs(centre[1]), abs(centre[2]))
    margins = np.empty(3)
    for k in range(3):
        margins[k] = (per_axis * (abs(rotation[0, k]) + abs(rotation[1, k])
                                  + abs(rotation[2, k])) + floor)
        if not margins[k] <= _MARGIN_LIMIT:
            margins[k] = np.inf  # products may overflow: no bounds verdicts on this axis
    code = np.full(vertices.shape[0], _CODE_UNKNOWN, dtype=np.uint8)
    near = np.empty(n_faces, dtype=np.int64)
    count = 0
    for g in range(group_bounds.shape[0]):
        verdict = _bounds_verdict(group_bounds[g], centre, rotation, half, margins)
        if verdict == 1:
            continue
        if verdict == 2:
            return True, empty
        for c in range(g * CULL_GROUP_CHUNKS, min((g + 1) * CULL_GROUP_CHUNKS, n_chunks)):
            verdict = _bounds_verdict(chunk_bounds[c], centre, rotation, half, margins)
            if verdict == 1:
                continue
            if verdict == 2:
                return True, empty
            for f in range(c * CULL_CHUNK_FACES, min((c + 1) * CULL_CHUNK_FACES, n_faces)):
                shared = 0b111111
                for j in range(3):
                    i = faces[f, j]
                    bits = code[i]
                    if bits == _CODE_UNKNOWN:
                        bits = _outcode(vertices, i, centre, rotation, half)
                        if bits == 0:
                            return True, empty
                        code[i] = bits
                    shared &= bits
                if shared == 0:
                    near[count] = order[f]
                    count += 1
    return False, np.sort(near[:count])


@numba.njit(cache=True, nogil=True)
def boxes_cull(vertices, faces, order, chunk_bounds, group_bounds, margin, roundoff, floor,
               centres, rotations, halves):
    """
    Return ``box_cull`` of the k boxes of n poses, per pose up to its first box with a vertex in.

    ``centres`` and ``halves`` (n, k, 3) float64 metres, ``rotations`` (n, 3, 3) float64 (the
    axes of a pose's boxes as columns); the other arguments as ``box_cull``. Returns
    ``verdicts`` (n, k) int64 (0: no face near, 1: a vertex inside, 2: faces near; 0 after a
    pose's first 1), ``near`` (total,) int64, the near faces of every box in turn, and
    ``ends`` (n, k) int64, where each box's run of ``near`` ends.
    """
    n, k = centres.shape[0], centres.shape[1]
    verdicts = np.zeros((n, k), dtype=np.int64)
    ends = np.zeros((n, k), dtype=np.int64)
    near = np.empty(64, dtype=np.int64)  # grown by doubling: one copy per doubling
    count = 0
    for p in range(n):
        for b in range(k):
            inside, faces_near = box_cull(vertices, faces, order, chunk_bounds, group_bounds,
                                          margin, roundoff, floor, centres[p, b],
                                          rotations[p], halves[p, b])
            if inside:
                verdicts[p, b] = 1
                ends[p, b:] = count
                break
            m = faces_near.shape[0]
            if m:
                verdicts[p, b] = 2
                if count + m > near.shape[0]:
                    grown = np.empty(max(2 * near.shape[0], count + m), dtype=np.int64)
                    grown[:count] = near[:count]
                    near = grown
                near[count:count + m] = faces_near
                count += m
            ends[p, b] = count
    return verdicts, near[:count], ends


@numba.njit(cache=True, nogil=True)
def near_submesh(faces, near):
    """
    Return the triangles ``near`` of a mesh as a mesh of their own vertices (for fcl).

    ``faces`` (m, 3) int32, ``near`` (k,) int64 face indices. Returns ``used`` (u,) int64,
    the vertices of those faces, ascending, and ``local`` (k, 3) int32, each face's corners
    as indices into ``used``: ``np.unique(faces[near], return_inverse=True)``.
    """
    k = near.shape[0]
    flat = np.empty(3 * k, dtype=np.int64)
    for f in range(k):
        for j in range(3):
            flat[3 * f + j] = faces[near[f], j]
    ordered = np.sort(flat)
    used = np.empty(3 * k, dtype=np.int64)
    count = 0
    for i in range(3 * k):
        if count == 0 or ordered[i] != used[count - 1]:
            used[count] = ordered[i]
            count += 1
    used = used[:count].copy()
    local = np.searchsorted(used, flat).astype(np.int32).reshape(k, 3)
    return used, local


@numba.njit(cache=True, nogil=True)
def box_cull_reference(vertices, faces, centre, rotation, half):
    """
    Return ``(inside, near)`` of the brute-force cull (the reference of ``box_cull``, tests).

    ``vertices`` (n, 3) float64 metres, ``faces`` (m, 3) int32; box as in ``box_cull``.
    Every vertex's outcode, then every face: ``near`` (k,) int64 ascending.
    """
    n = vertices.shape[0]
    code = np.empty(n, dtype=np.uint8)
    for i in range(n):
        bits = _outcode(vertices, i, centre, rotation, half)
        if bits == 0:
            return True, np.empty(0, dtype=np.int64)
        code[i] = bits
    near = np.empty(faces.shape[0], dtype=np.int64)
    count = 0
    for f in range(faces.shape[0]):
        if (code[faces[f, 0]] & code[faces[f, 1]] & code[faces[f, 2]]) == 0:
            near[count] = f
            count += 1
    return False, near[:count]
