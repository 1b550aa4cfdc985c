"""
Closing the pads on the mesh, and python-fcl collision checks of fingers and palm.

``ObjectGeometry`` answers the pad-closing and box queries of one mesh; its rays go through the
object's ray scene (``grasping.rays.RayScene``), shared with the mesh contact model.

Pad closing (``close_pads``): each pad is a rectangle ``pad_width`` (x) by ``pad_length`` (z);
a grid of ``PAD_RAY_GRID`` x ``PAD_RAY_GRID`` rays over it, cast along the closing axis from
outside the object towards the grasp centre, finds where the pad first touches the mesh (the
ray with the least distance). That fixes the touch width (distance between the pad faces when
both just touch) and the grasp centre along the closing axis, so non-symmetric contacts are
handled. The centre ray tells which face, hence which region, the pad centre lands on.

Collision model (``collides``), in the gripper frame at the touch width ``w``, with the
fingers moving in from the fully open position:

- finger at -y: box x in [-finger_width/2, finger_width/2], z in [palm_z, fingertip_z],
  y in [-(max_opening/2 + finger_thickness), -(w/2 + clearance)]: the finger body and the
  volume it sweeps while closing from ``max_opening`` to ``w``. ``clearance`` (the planner
  uses the indentation depth) leaves out the soft layer of the pad, so the intended pad
  contact, pressed ``indentation_depth`` into the surface, does not count as collision;
  anything protruding further towards the finger does. The finger at +y is the mirror image.
- palm: box ``palm_depth`` (x) by ``palm_width`` (y), from the palm face z = palm_z back to
  palm_z - palm_thickness - approach_length: the palm and the corridor it travels along +z
  to get there from outside the object (``approach_length`` = the mesh's bounding-box
  diagonal by default), so postures that put the palm inside a concavity or behind a handle
  collide.

Box queries (``box_collides``) run python-fcl against only the triangles that can meet the
box: an exact cull in the box's frame first drops every triangle whose three corners lie
beyond the same face plane of the box (such a triangle cannot meet it) and answers at once
when a mesh vertex lies inside the box (its triangles meet it); fcl then decides on the
remaining triangles, which straddle the box's slabs near its edges. Same answers as fcl against
the whole mesh, without building the BVH of a 16k-face scan (about 50 ms) for a few dozen
boxes.
"""

import fcl
import numba
import numpy as np
from quadgrasp_core.errors import in_batches, ParameterError
from quadgrasp_core.grasping.rays import RayScene

# Rays per side of a pad (odd, so that the pad centre is one of them): 5 x 5 = 25 rays per pad.
PAD_RAY_GRID = 5
# A ray origin is put this many mesh bounding-box diagonals beyond the object.
RAY_START_FACTOR = 1.5
# Pad rays of the first batch of postures of ``close_pads`` when a deadline is checked (later
# batches as many postures as took about ``errors.BATCH_SECONDS``).
POSTURE_BATCH_FIRST_RAYS = 1 << 12


class ObjectGeometry:
    """
    Pad closing and gripper collision queries on one mesh (built once, reused).

    Parameters
    ----------
    scene : grasping.rays.RayScene
        The object's ray scene (shared with ``grasping.contact.mesh.MeshContact``); its
        arrays are the mesh the boxes are checked against.

    """

    def __init__(self, scene):
        if not isinstance(scene, RayScene):
            raise ParameterError(
                f'ObjectGeometry needs a grasping.rays.RayScene, got {type(scene).__name__}; '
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
            Checked between batches of rays (``grasping.rays``); None: the thread's ambient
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

    def collides(self, gripper, position, rotation, width, clearance, approach_length=None):
        """
        Return the name of the first gripper part that collides with the mesh, or ''.

        Parts are checked in the order fingers (-y, +y), palm; see ``gripper_boxes`` for the
        arguments and the module docstring for the model.
        """
        rotation = np.asarray(rotation, dtype=np.float64)
        for part, half, centre in self.gripper_boxes(
                gripper, np.asarray(position, dtype=np.float64), rotation, width, clearance,
                approach_length):
            if self.box_collides(half, centre, rotation):
                return part
        return ''

    def box_collides(self, half, centre, rotation):
        """
        Return True when the solid oriented box meets the mesh (python-fcl, see the module).

        ``half`` (3,) metres half extents, ``centre`` (3,) metres, ``rotation`` (3, 3) the box
        axes as columns (mesh frame).
        """
        half = np.ascontiguousarray(half, dtype=np.float64)
        centre = np.ascontiguousarray(centre, dtype=np.float64)
        rotation = np.ascontiguousarray(rotation, dtype=np.float64)
        inside, near = _box_cull(self._cull_vertices, self._cull_faces, centre, rotation, half)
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


@numba.njit(cache=True, nogil=True)
def _box_cull(vertices, faces, centre, rotation, half):
    """
    Return ``(inside, near)`` of an oriented box against a triangle mesh (exact cull).

    ``inside``: a vertex lies in the closed box. Otherwise ``near`` (k,) int64: the triangles
    not entirely beyond one face plane of the box (the only ones that can meet it).
    """
    n = vertices.shape[0]
    code = np.empty(n, dtype=np.uint8)
    for i in range(n):
        bits = 0
        for k in range(3):
            value = ((vertices[i, 0] - centre[0]) * rotation[0, k]
                     + (vertices[i, 1] - centre[1]) * rotation[1, k]
                     + (vertices[i, 2] - centre[2]) * rotation[2, k])
            if value < -half[k]:
                bits |= 1 << k
            elif value > half[k]:
                bits |= 8 << k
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
