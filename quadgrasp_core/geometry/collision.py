"""
Closing the pads on the mesh, and python-fcl collision checks of fingers and palm.

``ObjectGeometry`` answers the queries of one mesh, its rays cast through the object's
``geometry.rays.RayScene``: ``close_pads`` finds where each pad (a grid of rays) first touches
the mesh, fixing the touch width, the grasp centre along the closing axis and the region under
each pad centre; ``collides`` checks the fingers (with the volume swept while closing, the
pads' soft layer left out) and the palm (with its approach corridor) at the grasp pose;
``box_collides`` answers one box exactly as fcl against the whole mesh would, after a
hierarchical cull; ``first_collisions`` the same for the boxes of many poses, culled in one
kernel call, and ``collisions`` the ``collides`` of many grasps (``gripper_box_arrays``: their
boxes, bit for bit those of ``gripper_boxes``). The cull and its kernels: ``geometry.box_cull``;
model: ``docs/collision.md``.
"""

import fcl
import numpy as np
from quadgrasp_core.errors import in_batches, ParameterError
from quadgrasp_core.geometry.box_cull import box_cull, boxes_cull, cull_hierarchy, near_submesh
from quadgrasp_core.geometry.rays import RayScene

# Rays per side of a pad (odd, so that the pad centre is one of them): 5 x 5 = 25 rays per pad.
PAD_RAY_GRID = 5
# A ray origin is put this many mesh bounding-box diagonals beyond the object.
RAY_START_FACTOR = 1.5
# The collision boxes of a grasp (``gripper_box_arrays``), in the order they are checked.
GRIPPER_PARTS = ('finger_-y', 'finger_+y', 'palm')
# Pad rays of the first batch of postures of ``close_pads`` when a deadline is checked (later
# batches as many postures as took about ``errors.BATCH_SECONDS``).
POSTURE_BATCH_FIRST_RAYS = 1 << 12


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
        in the mesh frame; the boxes' axes are the columns of ``rotation``. One pose's
        ``gripper_box_arrays``, bit for bit (as Python floats and ``rotation @ local``: a few
        times faster for one pose).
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

    def gripper_box_arrays(self, gripper, positions, rotations, widths, clearance,
                           approach_length=None):
        """
        Return the collision boxes of n grasps (parts ``GRIPPER_PARTS``) as arrays.

        Parameters
        ----------
        gripper : gripper.Gripper
            The gripper's dimensions.
        positions : (n, 3) float64, metres
            Grasp centres (mesh frame).
        rotations : (n, 3, 3) float64
            Columns gripper x, y (closing), z (approach): the boxes' axes.
        widths : (n,) float64, metres
            Touch widths.
        clearance : float, metres
            The pad layer left out of the fingers.
        approach_length : float, metres, optional
            The palm's corridor behind it (None: the mesh diagonal).

        Returns
        -------
        halves, centres : (n, 3, 3) float64, metres, contiguous
            Half extents and centres of the boxes ``GRIPPER_PARTS`` of each grasp (mesh
            frame); a grasp's finger rows are meaningless where ``fingers`` is False.
        fingers : (n,) bool
            Whether the grasp has finger boxes: the fingers' inner faces (``width / 2 +
            clearance`` from the centre) lie inside their outer ones (fully open, plus the
            finger thickness).

        """
        if approach_length is None:
            approach_length = self.diagonal
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 1, 3)
        rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 1, 3, 3)
        inner = 0.5 * np.asarray(widths, dtype=np.float64).reshape(-1) + clearance
        outer = 0.5 * gripper.max_opening + gripper.finger_thickness
        z0, z1 = gripper.palm_z, gripper.fingertip_z
        palm_z0 = z0 - gripper.palm_thickness - approach_length
        # Box k's centre in the grasp frame, (n, 3, 3): the fingers at -y and +y, the palm.
        local = np.zeros((len(inner), 3, 3))
        local[:, 1, 1] = 0.5 * (outer + inner)
        local[:, 0, 1] = -local[:, 1, 1]
        local[:, :, 2] = (0.5 * (z0 + z1), 0.5 * (z0 + z1), 0.5 * (palm_z0 + z0))
        halves = np.empty((len(inner), 3, 3))
        halves[:, :2] = (0.5 * gripper.finger_width, 0.0, 0.5 * (z1 - z0))
        halves[:, :2, 1] = (0.5 * (outer - inner))[:, None]
        halves[:, 2] = (0.5 * gripper.palm_depth, 0.5 * gripper.palm_width, 0.5 * (z0 - palm_z0))
        # One matrix-vector product per box, as ``rotation @ local`` of one box.
        centres = positions + np.matmul(rotations, local[..., None])[..., 0]
        return halves, centres, outer > inner

    def collisions(self, gripper, positions, rotations, widths, clearance,
                   approach_length=None):
        """
        Return ``collides`` of n grasps (list of str), their boxes culled in one call per set.

        Arguments as ``gripper_box_arrays``; the grasps with finger boxes and those without
        (the palm alone) go to ``first_collisions`` separately.
        """
        rotations = np.ascontiguousarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
        halves, centres, fingers = self.gripper_box_arrays(
            gripper, positions, rotations, widths, clearance, approach_length)
        out = [''] * len(rotations)
        for rows, first in ((np.flatnonzero(fingers), 0),
                            (np.flatnonzero(~fingers), len(GRIPPER_PARTS) - 1)):
            if len(rows):
                for i, part in zip(rows.tolist(), self.first_collisions(
                        GRIPPER_PARTS[first:], np.ascontiguousarray(halves[rows, first:]),
                        np.ascontiguousarray(centres[rows, first:]), rotations[rows])):
                    out[i] = part
        return out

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
        verdicts, near, ends = boxes_cull(self._cull_vertices, *self._cull_tree, centres,
                                          rotations, halves)
        out = [''] * len(verdicts)
        k = len(parts)
        # Each box's run of ``near`` starts where the one before it (in pose order) ends; only
        # the boxes the cull did not decide need a look, in order, up to a pose's first hit.
        flat = verdicts.ravel()
        ends = ends.ravel().tolist()
        decided = -1
        # The fcl mesh of each near set, built once per call: the boxes of nearby poses (a
        # robustness estimate's samples) often leave the same faces.
        meshes = {}
        for index in np.flatnonzero(flat).tolist():
            p, b = divmod(index, k)
            if p != decided and (flat[index] == 1 or self._culled_answer(
                    (False, near[ends[index - 1] if index else 0:ends[index]]), halves[p, b],
                    centres[p, b], rotations[p], meshes)):
                out[p] = parts[b]
                decided = p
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
            box_cull(self._cull_vertices, *self._cull_tree, centre, rotation, half), half,
            centre, rotation)

    def _culled_answer(self, cull, half, centre, rotation, meshes=None):
        """
        Return whether the box meets the mesh, given its cull ``(inside, near)``.

        ``near`` (k,) int64 indices into ``_cull_faces``, ascending (fcl decides on them); box
        arguments as in ``box_collides``, float64 and contiguous. ``meshes``: a dict of the fcl
        meshes of near sets built so far (by ``near.tobytes()``), used and filled; None: none.
        """
        inside, near = cull
        if inside:
            return True  # a vertex inside the closed box: its triangles meet it
        if len(near) == 0:
            return False  # every triangle lies beyond one face plane of the box
        key = near.tobytes()
        mesh = None if meshes is None else meshes.get(key)
        if mesh is None:
            used, local = near_submesh(self._cull_faces, near)
            bvh = fcl.BVHModel()
            bvh.beginModel(len(used), len(near))
            bvh.addSubModel(self._cull_vertices[used], local)
            bvh.endModel()
            mesh = fcl.CollisionObject(bvh, fcl.Transform())
            if meshes is not None:
                meshes[key] = mesh
        box = fcl.CollisionObject(fcl.Box(*(2.0 * half)), fcl.Transform(rotation, centre))
        return fcl.collide(box, mesh, fcl.CollisionRequest(), fcl.CollisionResult()) > 0


def point_in_box(points, half, centre, rotation):
    """
    Return which points lie inside an oriented box (a brute-force reference for tests).

    ``points`` (p, 3) metres; ``half`` (3,) half extents; ``centre`` (3,); ``rotation``
    (3, 3) box axes as columns. Returns (p,) bool.
    """
    local = (np.asarray(points, dtype=np.float64) - centre) @ rotation
    return np.all(np.abs(local) <= half, axis=1)
