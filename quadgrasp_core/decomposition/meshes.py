"""
Mesh intake: validate, clean and orient a triangle mesh before it is decomposed.

Real meshes arrive with duplicate vertices (UV seams), collapsed and zero-area faces, duplicate
faces, stray fragments, open boundaries, non-manifold edges and, for some scans, inward-facing
normals. :func:`clean_mesh` repairs what can be repaired without changing the geometry and
reports every repair in an :class:`IntakeReport`; what cannot be used raises
:class:`~quadgrasp_core.errors.MeshError`.
"""

import dataclasses
import hashlib
import struct

import numba
import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.decomposition.extent import least_box_diagonal
from quadgrasp_core.errors import check_deadline, MeshError
from scipy import sparse
from scipy.sparse import csgraph

# Buckets of :func:`_stable_order` up to this many entries are sorted by insertion; larger
# ones (a vertex of high valence) by a merge sort, so no input is quadratic.
INSERTION_SORT_ENTRIES = 16


@dataclasses.dataclass(frozen=True)
class IntakeReport:
    """What :func:`clean_mesh` found and changed (counts)."""

    input_vertices: int
    input_faces: int
    merged_vertices: int
    unreferenced_vertices: int
    collapsed_faces: int
    zero_area_faces: int
    duplicate_faces: int
    components: int
    flipped_components: int
    small_components: int
    boundary_edges: int
    nonmanifold_edges: int
    inconsistent_edges: int

    @property
    def dropped_faces(self):
        """Return the number of input faces that are not in the cleaned mesh."""
        return self.collapsed_faces + self.zero_area_faces + self.duplicate_faces

    def summary(self):
        """Return a one-line human-readable account of the repairs."""
        return (
            f'{self.input_faces} faces in, {self.input_faces - self.dropped_faces} kept '
            f'(dropped {self.collapsed_faces} collapsed, {self.zero_area_faces} zero-area, '
            f'{self.duplicate_faces} duplicate); merged {self.merged_vertices} duplicate '
            f'vertices, removed {self.unreferenced_vertices} unreferenced; '
            f'{self.components} components ({self.small_components} small), flipped '
            f'{self.flipped_components} inward-facing; {self.boundary_edges} boundary, '
            f'{self.nonmanifold_edges} non-manifold, {self.inconsistent_edges} '
            f'inconsistently wound edges')


@dataclasses.dataclass(frozen=True, eq=False)
class CleanMesh:
    """
    A validated, cleaned and outward-oriented triangle mesh.

    Attributes
    ----------
    vertices : (n, 3) float64, metres
    faces : (m, 3) int64, indices into ``vertices``, counter-clockwise seen from outside
    face_normals : (m, 3) float64, outward unit normals
    face_areas : (m,) float64, square metres
    source_faces : (m,) int64, index of each face in the input ``faces``
    face_components : (m,) int64, connected component (shared edges) of each face
    face_adjacency : (e, 2) int64, pairs of faces sharing an edge, first index smaller
    report : IntakeReport
    scale : float, metres, diagonal of the least bounding box of ``vertices`` over a grid
        of frames about their principal axes (``least_box_diagonal``: it turns with the
        mesh, so the decomposition's relative tolerances do not depend on the mesh's frame)

    """

    vertices: np.ndarray
    faces: np.ndarray
    face_normals: np.ndarray
    face_areas: np.ndarray
    source_faces: np.ndarray
    face_components: np.ndarray
    face_adjacency: np.ndarray
    report: IntakeReport
    scale: float

    @property
    def bounds(self):
        """Return the axis-aligned bounds, (2, 3) float64, metres (min row, max row)."""
        return np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def area(self):
        """Return the total surface area, square metres."""
        return float(self.face_areas.sum())


def validated_mesh_arrays(vertices, faces, all_vertices_finite=False):
    """
    Return the vertex and face arrays of a triangle mesh, checked, as float64 and int64.

    Only array checks are made (no cleaning): shapes, dtypes, emptiness, index range and finite
    coordinates. :func:`clean_mesh` calls it first; message adapters can call it to reject a
    malformed message with the same words.

    Parameters
    ----------
    vertices : (n, 3) array_like of float, metres
        Vertex coordinates.
    faces : (m, 3) array_like of int
        Vertex indices of each triangle, each in ``[0, n)``. Floats are accepted when they are
        whole numbers.
    all_vertices_finite : bool
        False (default): only vertices that some face uses must be finite (unused ones are
        dropped at intake anyway). True: every vertex must be finite.

    Returns
    -------
    vertices : (n, 3) float64, metres
    faces : (m, 3) int64

    Raises
    ------
    MeshError
        Non-numeric input, wrong shapes, no vertices or no triangles, non-integer or
        out-of-range indices, NaN or infinite coordinates; the message says which vertex or
        triangle is wrong and what to send instead.

    """
    v_raw = _array(vertices, 'mesh vertices are not numeric ({}); send an (n, 3) array of '
                   'coordinates in metres')
    if v_raw.dtype.kind not in 'iuf':
        raise MeshError(
            f'mesh vertices must be real numbers, got {_dtype_words(v_raw.dtype)}; send an '
            f'(n, 3) array of float coordinates in metres')
    v = v_raw.astype(np.float64, copy=False)
    f_raw = _array(faces, 'mesh faces are not an integer array ({}); send an (m, 3) array of '
                   'vertex indices')
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(
            f'mesh vertices must have shape (n, 3), got {v.shape}: one row x, y, z (metres) '
            f'per vertex')
    if f_raw.ndim != 2 or f_raw.shape[1] != 3:
        raise MeshError(
            f'mesh faces must have shape (m, 3) (triangles), got {f_raw.shape}: one row of '
            f'three vertex indices per triangle')
    if len(f_raw) == 0:
        raise MeshError(
            f'the mesh has no triangles ({len(v)} vertices, 0 faces); send at least '
            f'{tolerances.MIN_FACES} triangles')
    if len(v) == 0:
        raise MeshError(
            f'the mesh has {len(f_raw)} triangles but no vertices; send the vertices the '
            'triangles index')
    if f_raw.dtype.kind not in 'iuf':
        raise MeshError(
            f'face indices must be integers (vertex indices), got {_dtype_words(f_raw.dtype)}; '
            f'send an (m, 3) integer array, three indices into the vertices per triangle')
    if f_raw.dtype.kind == 'f':
        whole = np.isfinite(f_raw) & (f_raw == np.round(f_raw))
        if not whole.all():
            bad = int(np.flatnonzero(~whole.all(axis=1))[0])
            raise MeshError(
                f'face indices must be integers (vertex indices), got dtype {f_raw.dtype} with '
                f'non-integral values (first: triangle {bad} = {f_raw[bad].tolist()}); send an '
                f'(m, 3) integer array, three indices into the vertices per triangle')
    # range check in the input's own dtype, so huge uint64 or float indices are reported as
    # given rather than wrapped by the cast
    bad_faces = ((f_raw < 0) | (f_raw >= len(v))).any(axis=1)
    if bad_faces.any():
        bad = np.flatnonzero(bad_faces)
        raise MeshError(
            f'face index out of range: {len(bad)} triangles have vertex indices outside '
            f'[0, {len(v)}) (first: triangle {bad[0]} = {f_raw[bad[0]].tolist()}); every '
            f'index must name one of the {len(v)} vertices')
    f = f_raw.astype(np.int64, copy=False)
    finite = np.isfinite(v).all(axis=1)
    if all_vertices_finite:
        bad_v = ~finite
    else:
        bad_v = ~finite & _used_vertices(f, len(v))
    if bad_v.any():
        bad = np.flatnonzero(bad_v)
        raise MeshError(
            f'{len(bad)} mesh vertices have NaN or infinite coordinates (first non-finite: '
            f'vertex {bad[0]} = {v[bad[0]].tolist()}); send finite coordinates in metres')
    used = finite if all_vertices_finite else _used_vertices(f, len(v))
    largest = float(np.max(np.abs(v[used]))) if used.any() else 0.0
    if largest > tolerances.MAX_COORDINATE:
        raise MeshError(
            f'the mesh is too large: its coordinates reach {largest:.3g} (scale of the mesh: '
            f'{_extent(v[used])} across), beyond {tolerances.MAX_COORDINATE:g}, where '
            f'areas and normals overflow; send coordinates in metres (a 10 cm object spans '
            f'0.1)')
    return v, f


def _array(value, problem):
    """Return ``np.asarray(value)``; raise MeshError ``problem`` (with the reason) if it fails."""
    try:
        return np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise MeshError(problem.format(exc)) from None


def _extent(points):
    """Return the bounding-box diagonal of points as words (it may overflow)."""
    with np.errstate(over='ignore', invalid='ignore'):
        diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    return f'{diag:.3g}' if np.isfinite(diag) else 'more than 1.8e308'


def _dtype_words(dtype):
    """Return how a non-numeric array dtype is named in a MeshError."""
    words = {'b': 'booleans', 'c': 'complex numbers', 'U': 'strings', 'S': 'bytes',
             'O': 'Python objects', 'M': 'dates', 'm': 'time spans', 'V': 'raw records'}
    return f'{words.get(dtype.kind, "values")} (dtype {dtype})'


def _used_vertices(faces, n_vertices):
    """Return the (n_vertices,) bool mask of the vertices that some face uses."""
    used = np.zeros(n_vertices, dtype=bool)
    used[faces.ravel()] = True
    return used


def _merge_vertices(v, f, used):
    """Snap used vertices to a fine grid and merge those in one cell; drop unused ones."""
    idx_used = np.flatnonzero(used)
    vu = v[idx_used]
    lo = vu.min(axis=0)
    with np.errstate(over='ignore', invalid='ignore'):
        extent = vu.max(axis=0) - lo
        diag = float(np.linalg.norm(extent))
    if not np.all(np.isfinite(extent)) or not np.isfinite(diag):
        raise MeshError(
            f'the mesh is too large to measure (extent {extent.tolist()} overflows); send '
            f'coordinates in metres')
    if not diag > 0.0 and np.any(extent > 0.0):
        raise MeshError(
            f'the mesh is too small to measure (extent {extent.tolist()} m underflows); send '
            f'coordinates in metres')
    if 0.0 < diag < tolerances.MIN_MESH_SCALE:
        raise MeshError(
            f'the mesh is too small: it spans {diag:.3g} across, below '
            f'{tolerances.MIN_MESH_SCALE:g}, where areas and volumes underflow; send '
            f'coordinates in metres (a 10 cm object spans 0.1)')
    if not diag > 0.0:
        raise MeshError(
            'all used vertices of the mesh coincide (zero size); send a mesh with extent, '
            'coordinates in metres')
    step = tolerances.MERGE_VERTICES_RELATIVE * diag
    q = np.floor((vu - lo) / step + 0.5).astype(np.int64)
    q = np.ascontiguousarray(q)
    keys = q.view(np.dtype((np.void, q.dtype.itemsize * 3))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    # keep unique vertices in order of first appearance, so results do not depend on hashing
    order = np.argsort(first, kind='stable')
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    new_of_used = rank[inverse.ravel()]
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[idx_used] = new_of_used
    new_v = vu[first[order]]
    merged = len(idx_used) - len(new_v)
    unreferenced = len(v) - len(idx_used)
    return new_v, remap[f], merged, unreferenced


@numba.njit(cache=True, nogil=True)
def _stable_order(major, minor, n_major):
    """
    Return the permutation that sorts entries by (major, minor), ties in index order.

    The same permutation as ``np.argsort(major * K + minor, kind='stable')`` for any K above
    ``minor``, in O(N + n_major) for small buckets: a counting sort by ``major``, then each
    bucket by ``minor`` (insertion sort, or a stable merge sort beyond
    ``INSERTION_SORT_ENTRIES``).

    Parameters
    ----------
    major : (N,) int64
        Primary key of every entry, in [0, n_major) (a vertex or face index).
    minor : (N,) int64
        Secondary key of every entry.
    n_major : int
        Number of primary keys.

    Returns
    -------
    (N,) int64 indices into the entries.

    """
    start = np.zeros(n_major + 1, dtype=np.int64)
    for i in range(major.shape[0]):
        start[major[i] + 1] += 1
    for k in range(n_major):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    order = np.empty(major.shape[0], dtype=np.int64)
    for i in range(major.shape[0]):
        order[fill[major[i]]] = i
        fill[major[i]] += 1
    for k in range(n_major):
        lo, hi = start[k], start[k + 1]
        if hi - lo <= 1:
            continue
        if hi - lo <= INSERTION_SORT_ENTRIES:
            for i in range(lo + 1, hi):
                e = order[i]
                key = minor[e]
                j = i - 1
                while j >= lo and minor[order[j]] > key:
                    order[j + 1] = order[j]
                    j -= 1
                order[j + 1] = e
        else:
            part = order[lo:hi].copy()
            sub = np.argsort(minor[part], kind='mergesort')
            for i in range(hi - lo):
                order[lo + i] = part[sub[i]]
    return order


def _edge_runs(faces, n_vertices):
    """
    Return the uses of the undirected edges of ``faces`` (m, 3) int64, sorted by edge.

    Returns ``order`` (3 m,) int64, the directed edges (face ``order // 3``) sorted by their
    undirected edge, ties in index order; ``same`` (3 m - 1,) bool, whether two consecutive
    sorted uses are of one edge; ``start`` and ``counts`` (e,) int64, the first sorted use and
    the number of uses of each edge; ``forward`` (3 m,) bool, per sorted use whether it runs
    from the lower vertex index to the higher.
    """
    a = faces[:, [0, 1, 2]].ravel()
    b = faces[:, [1, 2, 0]].ravel()
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    # the order of np.argsort(lo * n_vertices + hi, kind='stable')
    order = _stable_order(lo, hi, n_vertices)
    los = lo[order]
    his = hi[order]
    same = (los[1:] == los[:-1]) & (his[1:] == his[:-1])
    start = np.flatnonzero(np.r_[True, ~same])
    counts = np.diff(np.r_[start, len(los)])
    return order, same, start, counts, (a < b)[order]


def edge_statistics(faces, n_vertices):
    """
    Return ``(boundary, nonmanifold, inconsistent)`` edge counts of a triangle mesh.

    ``faces`` (m, 3) int64 indices below ``n_vertices``. ``boundary``: edges of one face;
    ``nonmanifold``: edges of more than two; ``inconsistent``: edges of two faces that
    traverse it the same way (the faces' windings disagree).
    """
    _, _, start, counts, forward = _edge_runs(np.asarray(faces, dtype=np.int64), n_vertices)
    return _edge_counts(start, counts, forward)


def _edge_counts(start, counts, forward):
    """Return the ``edge_statistics`` of edge runs (``_edge_runs``)."""
    boundary = int((counts == 1).sum())
    nonmanifold = int((counts > 2).sum())
    # an edge shared by two faces is consistently wound when they traverse it oppositely
    two = start[counts == 2]
    inconsistent = int((forward[two] == forward[two + 1]).sum())
    return boundary, nonmanifold, inconsistent


def _edge_structure(faces, n_vertices):
    """Return face adjacency pairs and edge statistics."""
    order, same, start, counts, forward = _edge_runs(faces, n_vertices)
    boundary, nonmanifold, inconsistent = _edge_counts(start, counts, forward)
    # consecutive entries of a run of equal edges are adjacent faces
    face_of = order // 3
    pairs = np.stack([face_of[:-1][same], face_of[1:][same]], axis=1)
    if len(pairs):
        first = np.minimum(pairs[:, 0], pairs[:, 1])
        second = np.maximum(pairs[:, 0], pairs[:, 1])
        keep = first != second
        first, second = first[keep], second[keep]
        # unique pairs in ascending (first, second) order
        po = _stable_order(first, second, len(faces))
        first, second = first[po], second[po]
        new = np.r_[True, (first[1:] != first[:-1]) | (second[1:] != second[:-1])]
        pairs = np.stack([first[new], second[new]], axis=1)
    else:
        pairs = np.zeros((0, 2), dtype=np.int64)
    return pairs.astype(np.int64), boundary, nonmanifold, inconsistent


def clean_mesh(vertices, faces, all_vertices_finite=False, deadline=None):
    """
    Return a validated, cleaned, outward-oriented copy of a triangle mesh.

    Duplicate vertices (closer than ``MERGE_VERTICES_RELATIVE`` of the diagonal) are merged,
    unreferenced vertices removed, collapsed, zero-area and duplicate faces dropped, and every
    connected component (faces sharing edges) whose signed volume about the mesh centre is
    negative is flipped, so that normals face outward. Open meshes, several shells, stray
    fragments and non-manifold edges are accepted and counted in the report.

    Parameters
    ----------
    vertices
        (n, 3) float64, metres
    faces
        (m, 3) integer, vertex indices of triangles
    all_vertices_finite
        Bool: True rejects a NaN or infinite vertex even when no face uses it (the node's
        rule for messages); False checks only the vertices that faces use.
    deadline
        None (the thread's ambient deadline, if any), absolute ``time.perf_counter()``
        seconds or an object with ``check(stage)``: checked between the steps
        (``PlanningTimeout``).

    Returns
    -------
    CleanMesh

    Raises
    ------
    MeshError
        Empty mesh, wrong shapes, non-integer or out-of-range indices, NaN or infinite
        coordinates of a used vertex, zero size, or fewer than ``MIN_FACES`` usable faces.

    """
    stage = 'the mesh intake'
    check_deadline(deadline, stage)
    v, f = validated_mesh_arrays(vertices, faces, all_vertices_finite)
    n_in, m_in = len(v), len(f)
    check_deadline(deadline, stage)
    v, f, merged, unreferenced = _merge_vertices(v, f, _used_vertices(f, len(v)))
    check_deadline(deadline, stage)
    source = np.arange(m_in, dtype=np.int64)

    collapsed = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    f, source = f[~collapsed], source[~collapsed]
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    zero = area <= tolerances.DEGENERATE_AREA_RELATIVE * diag * diag
    f, source, cross, area = f[~zero], source[~zero], cross[~zero], area[~zero]

    if len(f):
        # a face is a duplicate when an earlier face has the same three vertices
        sorted_f = np.sort(f, axis=1)
        n_v = np.int64(len(v))
        order = _stable_order(sorted_f[:, 0], sorted_f[:, 1] * n_v + sorted_f[:, 2], len(v))
        sf = sorted_f[order]
        repeat = np.r_[False, (sf[1:] == sf[:-1]).all(axis=1)]
        keep = np.ones(len(f), dtype=bool)
        keep[order[repeat]] = False
    else:
        keep = np.zeros(0, dtype=bool)
    duplicates = int((~keep).sum())
    f, source, cross, area = f[keep], source[keep], cross[keep], area[keep]

    if len(f) < tolerances.MIN_FACES:
        raise MeshError(
            f'only {len(f)} usable faces after cleaning (of {m_in}: {int(collapsed.sum())} '
            f'collapsed, {int(zero.sum())} zero-area, {duplicates} duplicate); need at least '
            f'{tolerances.MIN_FACES} triangles of non-zero area (a closed solid has at least 4)')

    # vertices no longer referenced after dropping faces
    used2 = _used_vertices(f, len(v))
    if not used2.all():
        remap = np.cumsum(used2) - 1
        unreferenced += int((~used2).sum())
        v = v[used2]
        f = remap[f]
    f = f.astype(np.int64)

    check_deadline(deadline, stage)
    pairs, boundary, nonmanifold, inconsistent = _edge_structure(f, len(v))
    check_deadline(deadline, stage)
    m = len(f)
    graph = sparse.coo_matrix(
        (np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    n_comp, comp = csgraph.connected_components(graph, directed=False)
    comp = comp.astype(np.int64)

    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    vc = v - centre
    tri_vol = np.einsum('ij,ij->i', vc[f[:, 0]], np.cross(vc[f[:, 1]], vc[f[:, 2]])) / 6.0
    comp_vol = np.bincount(comp, weights=tri_vol, minlength=n_comp)
    # flip a component only when its signed volume is clearly negative: an open flat sheet
    # has (almost) none, and then the input's winding is the only information
    comp_area = np.bincount(comp, weights=area, minlength=n_comp)
    flip_comp = comp_vol < -tolerances.ORIENTATION_VOLUME_RELATIVE * comp_area ** 1.5
    flipped = int(flip_comp.sum())
    flip = flip_comp[comp]
    if flipped:
        f[flip] = f[flip][:, [0, 2, 1]]
        cross[flip] = -cross[flip]
    normals = cross / (2.0 * area)[:, None]
    comp_sizes = np.bincount(comp, minlength=n_comp)
    small_size = max(tolerances.MIN_FACES, tolerances.SMALL_COMPONENT_FRACTION * m)
    small = int((comp_sizes < small_size).sum())

    report = IntakeReport(
        input_vertices=n_in, input_faces=m_in, merged_vertices=int(merged),
        unreferenced_vertices=int(unreferenced), collapsed_faces=int(collapsed.sum()),
        zero_area_faces=int(zero.sum()), duplicate_faces=duplicates, components=int(n_comp),
        flipped_components=flipped, small_components=small, boundary_edges=boundary,
        nonmanifold_edges=nonmanifold, inconsistent_edges=inconsistent)
    scale = least_box_diagonal(v, f, area, deadline)
    return CleanMesh(
        vertices=v, faces=f, face_normals=normals, face_areas=area, source_faces=source,
        face_components=comp, face_adjacency=pairs, report=report, scale=scale)


def mesh_digest(vertices, faces):
    """
    Return a hex content hash of a mesh (BLAKE2b of its coordinates and indices).

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Vertex coordinates.
    faces : (m, 3) int64
        Vertex indices of each triangle.

    Returns
    -------
    str
        32 hexadecimal characters; equal for equal arrays (compared as float64 and int64).

    """
    digest = hashlib.blake2b(digest_size=16)
    vertices = np.ascontiguousarray(vertices, dtype='<f8')
    faces = np.ascontiguousarray(faces, dtype='<i8')
    digest.update(struct.pack('<QQ', len(vertices), len(faces)))
    digest.update(vertices.tobytes())
    digest.update(faces.tobytes())
    return digest.hexdigest()
