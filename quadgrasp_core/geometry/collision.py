"""
Closing the pads on the mesh, and python-fcl collision checks of fingers and palm.

``ObjectGeometry`` answers the queries of one mesh, its rays cast through the object's
``geometry.rays.RayScene``: ``close_pads`` finds where each pad (a grid of rays) first touches
the mesh, fixing the touch width, the grasp centre along the closing axis and the region under
each pad centre; ``collides`` checks the fingers (with the volume swept while closing, the
pads' soft layer left out) and the palm (with its approach corridor) at the grasp pose;
``box_collides`` answers one box exactly as fcl against the whole mesh would, after a
hierarchical cull; ``first_collisions`` the same for the boxes of many poses, culled in one
kernel call. Model and cull: ``docs/collision.md``.
"""

import fcl
import numba
import numpy as np
from quadgrasp_core import tolerances
from quadgrasp_core.errors import in_batches, ParameterError
from quadgrasp_core.geometry.rays import RayScene

# Rays per side of a pad (odd, so that the pad centre is one of them): 5 x 5 = 25 rays per pad.
PAD_RAY_GRID = 5
# A ray origin is put this many mesh bounding-box diagonals beyond the object.
RAY_START_FACTOR = 1.5
# Pad rays of the first batch of postures of ``close_pads`` when a deadline is checked (later
# batches as many postures as took about ``errors.BATCH_SECONDS``).
POSTURE_BATCH_FIRST_RAYS = 1 << 12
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


class ObjectGeometry:
    """
    Pad closing and gripper collision queries on one mesh (built once, reused).

    Parameters
    ----------
    scene : geometry.rays.RayScene
        The object's ray scene (shared with ``mechanics.contact.mesh.MeshContact``); its
        arrays are the mesh the boxes are checked against.

    """

    def __init__(self, scene):
        if not isinstance(scene, RayScene):
            raise ParameterError(
                f'ObjectGeometry needs a geometry.rays.RayScene, got {type(scene).__name__}; '
                'build one with RayScene(vertices, faces)')
        self.scene = scene
        self.vertices = scene.vertices
        self.faces = scene.faces
        self.bounds = scene.bounds
        self.center = scene.center
        self.diagonal = scene.diagonal
        # The box cull looks at vertices: keep only those of some face (an unreferenced vertex
        # inside a box is no collision).
        used, inverse = np.unique(self.faces, return_inverse=True)
        self._cull_vertices = np.ascontiguousarray(self.vertices[used])
        self._cull_faces = inverse.reshape(-1, 3).astype(np.int32)
        self._cull_tree = cull_hierarchy(self._cull_vertices, self._cull_faces)

    def close_pads(self, gripper, positions, rotations, deadline=None, skip_unusable=False,
                   edge_contact=None, reaches=None):
        """
        Close both pads of each posture on the mesh along its closing axis.

        Parameters
        ----------
        gripper : gripper.Gripper
            Pad size (and ``max_opening`` when ``skip_unusable``).
        positions : (n, 3) float64, metres
            Nominal grasp centres.
        rotations : (n, 3, 3) float64
            Columns gripper x, y, z in the mesh frame.
        deadline : float or object with ``check(stage)``, optional
            Checked between batches of rays (``geometry.rays``); None: the thread's ambient
            deadline, if any. Raises ``PlanningTimeout`` when it passes.
        skip_unusable : bool
            False (default): every ray of every pad is cast. True: the two pad centre rays of
            every posture are cast first; a posture that they already rule out (a centre ray
            misses, or the touch width of the centre rays exceeds ``gripper.max_opening``:
            the full grid can only touch earlier, so its width is at least that) gets no
            further rays, and its outputs are those of the centre rays alone (``offset``,
            ``width`` and ``position`` of the centre rays, ``center_gap`` 0 on a hit,
            ``touch_face`` and ``touch_point`` the centre ray's). The planner's verdicts are
            the same either way (off the surface, or too wide); on a triangle soup, where
            almost every posture is too wide and a ray costs 10-50 times more than on a
            scan, it casts 25 times fewer rays.
        edge_contact : (n,) bool, optional
            Postures that may touch with part of a pad face, the pad centre passing beside
            the object (``postures.Posture.edge_contact``): their centre ray may miss, so
            ``skip_unusable`` never skips them. None: no such postures.
        reaches : (n,) float64, metres, optional
            Where a value is finite, the pads of that posture start at +-value along the
            closing axis from its nominal centre (the open gripper's pads, so that a pad
            closes on the nearest surface, the inside of a mug's wall or the far side of a
            ring's tube) instead of outside the whole mesh; a pad that starts inside the
            material then touches the inside of a face, and the swept-finger collision check
            (``collides``) rejects the posture. NaN or None: outside the whole mesh.

        Returns
        -------
        dict of arrays
            With the pad at -y first on axis 1:
            ``offset (n, 2)`` metres, the y coordinate (gripper frame of the nominal pose) of
            each pad face when it first touches, ``nan`` when none of its rays hits;
            ``center_face (n, 2)`` int64 face the pad centre ray hits (-1: miss);
            ``center_gap (n, 2)`` metres, how much further the centre ray travels than the
            first touching ray (0 when the pad centre touches first, ``inf`` when it misses);
            ``touch_face (n, 2)`` int64 face the first touching ray hits (-1: no hit);
            ``touch_point (n, 2, 3)`` metres, where it hits (``nan``: no hit);
            ``width (n,)`` metres, touch width (``nan`` unless both pads touch);
            ``position (n, 3)`` metres, grasp centre midway between the touching pad faces.

        """
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
        n = len(positions)
        count = PAD_RAY_GRID
        u = np.linspace(-0.5, 0.5, count) * gripper.pad_width
        v = np.linspace(-0.5, 0.5, count) * gripper.pad_length
        uu, vv = np.meshgrid(u, v, indexing='ij')
        uu, vv = uu.ravel(), vv.ravel()
        centre = (count * count) // 2
        y_axis = rotations[:, :, 1]
        reach = (np.linalg.norm(positions - self.center, axis=1)
                 + RAY_START_FACTOR * self.diagonal)
        if reaches is not None:
            reaches = np.asarray(reaches, dtype=np.float64).reshape(n)
            reach = np.where(np.isfinite(reaches), reaches, reach)
        out = {'offset': np.full((n, 2), np.nan),
               'center_face': np.full((n, 2), -1, dtype=np.int64),
               'center_gap': np.full((n, 2), np.inf),
               'touch_face': np.full((n, 2), -1, dtype=np.int64),
               'touch_point': np.full((n, 2, 3), np.nan)}
        rows = np.arange(n)
        if skip_unusable and n:
            self._cast_pads(out, rows, positions, rotations, reach, uu[[centre]],
                            vv[[centre]], 0, deadline)
            centre_width = out['offset'][:, 1] - out['offset'][:, 0]
            with np.errstate(invalid='ignore'):
                usable = ((out['center_face'] >= 0).all(axis=1)
                          & ~(centre_width > gripper.max_opening))
            if edge_contact is not None:
                usable |= np.asarray(edge_contact, dtype=bool).reshape(n)
            rows = rows[usable]
        if len(rows):
            ring = (uu / gripper.pad_width) ** 2 + (vv / gripper.pad_length) ** 2
            order = np.lexsort((np.arange(len(uu)), ring))
            self._cast_pads(out, rows, positions, rotations, reach, uu, vv, centre, deadline,
                            order)
        offsets = out['offset']
        width = offsets[:, 1] - offsets[:, 0]
        middle = 0.5 * (offsets[:, 0] + offsets[:, 1])
        position = positions + np.where(np.isfinite(middle), middle, 0.0)[:, None] * y_axis
        out['width'] = width
        out['position'] = position
        return out

    def _cast_pads(self, out, rows, positions, rotations, reach, uu, vv, centre, deadline,
                   order=None):
        """
        Cast the pad rays ``(uu, vv)`` of the postures ``rows`` and fill ``out`` for them.

        ``centre`` is the index of the pad centre ray in ``uu``; ``order`` the tie order of the
        rays (nearest the pad centre first), None for a single ray.
        """
        if order is None:
            order = np.arange(len(uu))

        def cast(lo, hi):
            self._cast_pad_rows(out, rows[lo:hi], positions, rotations, reach, uu, vv, centre,
                                deadline, order)

        # Postures in batches sized by time (the arrays of tens of thousands of postures, a
        # robustness estimate's samples, take hundreds of milliseconds to build and reduce).
        in_batches(len(rows), deadline, 'closing the pads on the mesh', cast,
                   max(1, POSTURE_BATCH_FIRST_RAYS // len(uu)))

    def _cast_pad_rows(self, out, rows, positions, rotations, reach, uu, vv, centre, deadline,
                       order):
        """Cast the pad rays of the postures ``rows`` and fill ``out`` (see ``_cast_pads``)."""
        positions, rotations, reach = positions[rows], rotations[rows], reach[rows]
        x_axis, y_axis, z_axis = rotations[:, :, 0], rotations[:, :, 1], rotations[:, :, 2]
        grid = (positions[:, None, :] + uu[None, :, None] * x_axis[:, None, :]
                + vv[None, :, None] * z_axis[:, None, :])
        local = np.arange(len(rows))
        for side, sign in enumerate((-1.0, 1.0)):
            origins = grid + (sign * reach)[:, None, None] * y_axis[:, None, :]
            directions = np.broadcast_to(-sign * y_axis[:, None, :], origins.shape)
            faces, dist = self.scene.first_hits(
                origins.reshape(-1, 3), directions.reshape(-1, 3), deadline=deadline,
                stage='closing the pads on the mesh')
            faces = faces.reshape(len(rows), -1)
            dist = dist.reshape(len(rows), -1)
            # A hit beyond the opposite open pad is no touch (only with short ``reaches``:
            # the default reach puts that point outside the mesh).
            dist = np.where(dist <= 2.0 * reach[:, None], dist, np.inf)
            faces = np.where(np.isfinite(dist), faces, -1)
            # First touching ray; ties go to the ray nearest the pad centre, then the lowest.
            first = order[np.argmin(dist[:, order], axis=1)]
            nearest = dist[local, first]
            hit = np.isfinite(nearest)
            hit_rows = rows[hit]
            out['offset'][hit_rows, side] = sign * (reach[hit] - nearest[hit])
            out['center_face'][rows, side] = faces[:, centre]
            out['center_gap'][hit_rows, side] = dist[hit, centre] - nearest[hit]
            out['touch_face'][hit_rows, side] = faces[hit, first[hit]]
            out['touch_point'][hit_rows, side] = (
                origins[hit, first[hit]] + nearest[hit, None] * directions[hit, first[hit]])

    def gripper_boxes(self, gripper, position, rotation, width, clearance,
                      approach_length=None):
        """
        Return the collision boxes of a grasp as ``(part, half_extents (3,), centre (3,))``.

        ``position`` (3,) metres and ``rotation`` (3, 3) give the grasp pose, ``width`` the
        touch width (metres), ``clearance`` (metres) the pad layer left out of the fingers,
        ``approach_length`` (metres, default the mesh diagonal) the palm corridor. Centres are
        in the mesh frame; the boxes' axes are the columns of ``rotation``.
        """
        if approach_length is None:
            approach_length = self.diagonal
        boxes = []
        inner = 0.5 * width + clearance
        outer = 0.5 * gripper.max_opening + gripper.finger_thickness
        if outer > inner:
            z0, z1 = gripper.palm_z, gripper.fingertip_z
            half = np.array([0.5 * gripper.finger_width, 0.5 * (outer - inner), 0.5 * (z1 - z0)])
            for part, sign in (('finger_-y', -1.0), ('finger_+y', 1.0)):
                local = np.array([0.0, sign * 0.5 * (outer + inner), 0.5 * (z0 + z1)])
                boxes.append((part, half, position + rotation @ local))
        z1 = gripper.palm_z
        z0 = z1 - gripper.palm_thickness - approach_length
        half = np.array([0.5 * gripper.palm_depth, 0.5 * gripper.palm_width, 0.5 * (z1 - z0)])
        local = np.array([0.0, 0.0, 0.5 * (z0 + z1)])
        boxes.append(('palm', half, position + rotation @ local))
        return boxes

    @staticmethod
    def box_arrays(boxes):
        """
        Return ``(parts, halves, centres)`` of ``(part, half, centre)`` boxes (``gripper_boxes``).

        ``parts`` list of str; ``halves`` and ``centres`` (k, 3) float64 contiguous, metres:
        the arguments of ``first_collision``.
        """
        return ([part for part, _, _ in boxes],
                np.ascontiguousarray([half for _, half, _ in boxes], dtype=np.float64),
                np.ascontiguousarray([centre for _, _, centre in boxes], dtype=np.float64))

    def collides(self, gripper, position, rotation, width, clearance, approach_length=None):
        """
        Return the name of the first gripper part that collides with the mesh, or ''.

        Parts are checked in the order fingers (-y, +y), palm; see ``gripper_boxes`` for the
        arguments and the module docstring for the model.
        """
        rotation = np.asarray(rotation, dtype=np.float64)
        return self.first_collision(*self.box_arrays(self.gripper_boxes(
            gripper, np.asarray(position, dtype=np.float64), rotation, width, clearance,
            approach_length)), rotation)

    def first_collision(self, parts, halves, centres, rotation):
        """
        Return the first of ``parts`` whose box meets the mesh, or '' (as ``box_collides``).

        ``halves`` and ``centres`` (k, 3) float64 metres, the boxes' half extents and centres
        (``box_arrays``), ``rotation`` (3, 3) their axes as columns: one kernel call culls
        them all, fcl decides the boxes the cull leaves open, in order.
        """
        rotation = np.ascontiguousarray(rotation, dtype=np.float64)
        return self.first_collisions(parts, halves[None], centres[None], rotation[None])[0]

    def first_collisions(self, parts, halves, centres, rotations):
        """
        Return ``first_collision`` of n poses (list of str), their boxes culled in one call.

        ``halves`` and ``centres`` (n, k, 3) float64 metres, ``rotations`` (n, 3, 3) float64,
        all contiguous; ``parts`` the k part names, the same for every pose.
        """
        verdicts, near, ends = _boxes_cull(self._cull_vertices, *self._cull_tree, centres,
                                           rotations, halves)
        out = [''] * len(verdicts)
        start = 0
        for p in range(len(verdicts)):
            for k, part in enumerate(parts):
                if verdicts[p, k] == 1 or (verdicts[p, k] == 2 and self._culled_answer(
                        (False, near[start:ends[p, k]]), halves[p, k], centres[p, k],
                        rotations[p])):
                    out[p] = part
                    break
                start = ends[p, k]
            start = ends[p, -1] if len(parts) else start
        return out

    def box_collides(self, half, centre, rotation):
        """
        Return True when the solid oriented box meets the mesh (python-fcl, see the module).

        ``half`` (3,) metres half extents, ``centre`` (3,) metres, ``rotation`` (3, 3) the box
        axes as columns (mesh frame).
        """
        half = np.ascontiguousarray(half, dtype=np.float64)
        centre = np.ascontiguousarray(centre, dtype=np.float64)
        rotation = np.ascontiguousarray(rotation, dtype=np.float64)
        return self._culled_answer(
            _box_cull(self._cull_vertices, *self._cull_tree, centre, rotation, half), half,
            centre, rotation)

    def _culled_answer(self, cull, half, centre, rotation):
        """
        Return whether the box meets the mesh, given its cull ``(inside, near)``.

        ``near`` (k,) int64 indices into ``_cull_faces``, ascending (fcl decides on them); box
        arguments as in ``box_collides``, float64 and contiguous.
        """
        inside, near = cull
        if inside:
            return True  # a vertex inside the closed box: its triangles meet it
        if len(near) == 0:
            return False  # every triangle lies beyond one face plane of the box
        faces = self._cull_faces[near]
        used, inverse = np.unique(faces, return_inverse=True)
        bvh = fcl.BVHModel()
        bvh.beginModel(len(used), len(faces))
        bvh.addSubModel(self._cull_vertices[used], inverse.reshape(-1, 3).astype(np.int32))
        bvh.endModel()
        box = fcl.CollisionObject(fcl.Box(*(2.0 * half)), fcl.Transform(rotation, centre))
        return fcl.collide(box, fcl.CollisionObject(bvh, fcl.Transform()),
                           fcl.CollisionRequest(), fcl.CollisionResult()) > 0


def cull_hierarchy(vertices, faces):
    """
    Return the chunk hierarchy of a triangle mesh that ``_box_cull`` walks (see the module).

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
    above ``half_k``. ``vertices`` (n, 3) float64 metres; box as in ``_box_cull``. The
    arithmetic both culls share (``_box_cull`` and the brute-force ``box_cull_reference``).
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
    ``margin`` (3,) float64 metres per box axis, covers the round-off (see ``_box_cull``).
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
def _box_cull(vertices, faces, order, chunk_bounds, group_bounds, margin, roundoff, floor,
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
def _boxes_cull(vertices, faces, order, chunk_bounds, group_bounds, margin, roundoff, floor,
                centres, rotations, halves):
    """
    Return ``_box_cull`` of the k boxes of n poses, per pose up to its first box with a vertex in.

    ``centres`` and ``halves`` (n, k, 3) float64 metres, ``rotations`` (n, 3, 3) float64 (the
    axes of a pose's boxes as columns); the other arguments as ``_box_cull``. Returns
    ``verdicts`` (n, k) int64 (0: no face near, 1: a vertex inside, 2: faces near; 0 after a
    pose's first 1), ``near`` (total,) int64, the near faces of every box in turn, and
    ``ends`` (n, k) int64, where each box's run of ``near`` ends.
    """
    n, k = centres.shape[0], centres.shape[1]
    verdicts = np.zeros((n, k), dtype=np.int64)
    ends = np.zeros((n, k), dtype=np.int64)
    near = np.empty(0, dtype=np.int64)
    for p in range(n):
        for b in range(k):
            inside, faces_near = _box_cull(vertices, faces, order, chunk_bounds, group_bounds,
                                           margin, roundoff, floor, centres[p, b],
                                           rotations[p], halves[p, b])
            if inside:
                verdicts[p, b] = 1
                ends[p, b:] = near.shape[0]
                break
            if faces_near.shape[0]:
                verdicts[p, b] = 2
                near = np.concatenate((near, faces_near))
            ends[p, b] = near.shape[0]
    return verdicts, near, ends


@numba.njit(cache=True, nogil=True)
def box_cull_reference(vertices, faces, centre, rotation, half):
    """
    Return ``(inside, near)`` of the brute-force cull (the reference of ``_box_cull``, tests).

    ``vertices`` (n, 3) float64 metres, ``faces`` (m, 3) int32; box as in ``_box_cull``.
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


def point_in_box(points, half, centre, rotation):
    """
    Return which points lie inside an oriented box (a brute-force reference for tests).

    ``points`` (p, 3) metres; ``half`` (3,) half extents; ``centre`` (3,); ``rotation``
    (3, 3) box axes as columns. Returns (p,) bool.
    """
    local = (np.asarray(points, dtype=np.float64) - centre) @ rotation
    return np.all(np.abs(local) <= half, axis=1)
