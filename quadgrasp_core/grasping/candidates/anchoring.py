"""
Region axes that follow the object, its support plane and gravity, not the mesh's frame.

A fit's principal axes come out of an eigensolver with an arbitrary sign each, and where
semi-axes are equal (a round cylinder's section, a sphere, a disc or square face) with an
arbitrary turn inside their plane as well: both follow the mesh's coordinate axes and
round-off, and the postures built on them (four approaches 90 degrees apart about a lying
bottle) turn with the mesh's frame. ``anchored`` returns a region, or its frame, whose axes
are fixed by geometry instead: axes whose semi-axes agree within ``ROUND_RELATIVE`` are turned
onto the first anchor that projects onto their plane by at least ``ANCHOR_PROJECTION`` (the
support normal, the region's centroid offset from its quadric's centre, the object's
principal axes), and every axis gets the sign of the first anchor it is not perpendicular to.
Rules and measurements: docs/postures.md, "Frame-free postures".
"""

import dataclasses

import numpy as np
from quadgrasp_core.decomposition.extent import surface_moment
from quadgrasp_core.decomposition.surfaces import SurfaceType
from quadgrasp_core.grasping.candidates.region_frames import CylinderFrame, PlaneFrame
from quadgrasp_core.grasping.candidates.region_frames import region_axes, region_vertices

__all__ = ['ANCHOR_PROJECTION', 'Anchors', 'anchored', 'anchored_rotation', 'ROUND_RELATIVE',
           'SIGN_COSINE']

#: Semi-axes within this fraction of the larger are equal: their axes are anchored (fits of
#: tessellated round bodies agree to 0.2 %, of scanned cans to 0.7 %).
ROUND_RELATIVE = 0.02
#: An anchor turns a set of equal axes when its projection onto their span is at least this
#: long (the anchor is more than about 6 degrees out of the plane normal to them).
ANCHOR_PROJECTION = 0.1
#: An axis takes the sign of the first anchor whose cosine with it is at least this.
SIGN_COSINE = 1e-3
# The region's centroid offset from its quadric's centre is an anchor when at least this
# fraction of its mean finite semi-axis long (a cap on the end of a capsule, not a full sphere).
OFFSET_RELATIVE = 0.05
# An object axis signs region axes when its normalised third moment exceeds this.
SKEW_RELATIVE = 1e-6
# The quadric region types whose own axes make postures.
_QUADRIC = frozenset({SurfaceType.ELLIPSOID, SurfaceType.ELLIPTIC_CYLINDER, SurfaceType.PLANE})


@dataclasses.dataclass(frozen=True)
class Anchors:
    """
    The directions that fix region axes: the support normal, then the object's axes.

    Attributes
    ----------
    up : (3,) float64 unit or None
        The support plane's normal (into free space); None without a support plane.
    axes : tuple of (3,) float64 unit
        The object's principal axes of area whose moment differs from the others' by more
        than ``ROUND_RELATIVE`` (larger moment first), each signed towards the side where
        the surface reaches farther (its third moment positive; unsigned ones are left out
        of ``signed``).
    signed : tuple of bool
        Per axis, whether its sign is fixed by the geometry (third moment not ~0).

    """

    up: object
    axes: tuple
    signed: tuple

    @classmethod
    def of(cls, mesh, plane=None):
        """Return the anchors of a ``CleanMesh`` on a ``scene.SupportPlane`` (or None)."""
        areas = np.asarray(mesh.face_areas, dtype=np.float64)
        moment, local = surface_moment(np.asarray(mesh.vertices, dtype=np.float64),
                                       np.asarray(mesh.faces), areas)
        values, vectors = np.linalg.eigh(moment)
        top = float(values.max())
        axes, signed = [], []
        for k in (2, 1, 0):
            others = [values[j] for j in range(3) if j != k]
            if min(abs(values[k] - v) for v in others) <= ROUND_RELATIVE * top:
                continue
            axis = vectors[:, k]
            along = local @ axis  # (m, 3) corner coordinates along the axis
            # Third moment of the corners along the axis, area-weighted: a signed, frame-free
            # measure of which way the surface reaches farther (~0 for a symmetric body).
            skew = float((areas * (along ** 3).mean(axis=1)).sum())
            spread = float((areas * (along ** 2).mean(axis=1)).sum())
            total = float(areas.sum())
            axes.append(-axis if skew < 0.0 else axis)
            signed.append(abs(skew) > SKEW_RELATIVE * total * (spread / total) ** 1.5)
        up = None if plane is None else np.asarray(plane.normal, dtype=np.float64)
        return cls(up=up, axes=tuple(axes), signed=tuple(signed))

    def directions(self, offset=None):
        """Return ``[(direction, signed)]``: up, the region's ``offset`` (or None), the axes."""
        out = [] if self.up is None else [(self.up, True)]
        if offset is not None:
            out.append((offset, True))
        out.extend(zip(self.axes, self.signed))
        return out


def _equal_groups(semi):
    """Return the index lists of axes whose finite positive semi-axes agree (size >= 2)."""
    semi = np.asarray(semi, dtype=np.float64)
    usable = [k for k in range(3) if np.isfinite(semi[k]) and semi[k] > 0.0]
    groups = []
    for k in usable:
        for group in groups:
            if all(abs(semi[k] - semi[j]) <= ROUND_RELATIVE * max(semi[k], semi[j])
                   for j in group):
                group.append(k)
                break
        else:
            groups.append([k])
    return [g for g in groups if len(g) >= 2]


def _complement(basis, chosen):
    """Return orthonormal columns spanning ``basis``'s span orthogonal to ``chosen``."""
    projected = basis.copy()
    for unit in chosen:
        projected -= np.outer(unit, unit @ projected)
    order = np.argsort(-np.linalg.norm(projected, axis=0), kind='stable')
    out = []
    for j in order[:basis.shape[1] - len(chosen)]:
        vector = projected[:, j].copy()
        for unit in out:
            vector -= (unit @ vector) * unit
        out.append(vector / np.linalg.norm(vector))
    return out


def _turned(basis, directions):
    """Return ``basis`` (3, k) orthonormal turned within its span onto the anchors in order."""
    chosen = []
    for direction, _ in directions:
        if len(chosen) == basis.shape[1] - 1:
            break
        projection = basis @ (basis.T @ direction)
        for unit in chosen:
            projection -= (unit @ projection) * unit
        length = float(np.linalg.norm(projection))
        if length >= ANCHOR_PROJECTION:
            chosen.append(projection / length)
    if not chosen:
        return basis
    return np.column_stack(chosen + _complement(basis, chosen))


def anchored_rotation(rotation, semi, directions, keep_last=False):
    """
    Return a rotation whose equal axes are anchored and whose axes are signed by geometry.

    ``rotation`` (3, 3) float64 (columns r1, r2, r3, right-handed), ``semi`` (3,) float64
    metres (inf for a cylinder's axis, 0 for a plane's normal: never turned), ``directions``
    ``[(unit (3,), signed)]`` from ``Anchors.directions``. ``keep_last``: r3 keeps its
    direction (a plane's outward normal) and r2 is set by the handedness; otherwise r3 is.
    """
    out = np.array(rotation, dtype=np.float64)
    for group in _equal_groups(semi):
        out[:, group] = _turned(out[:, group], directions)
    signed = [d for d, sure in directions if sure]
    free = (0,) if keep_last else (0, 1)
    for k in free:
        for direction in signed:
            cosine = float(out[:, k] @ direction)
            if abs(cosine) >= SIGN_COSINE:
                if cosine < 0.0:
                    out[:, k] = -out[:, k]
                break
    if keep_last:
        out[:, 1] = np.cross(out[:, 2], out[:, 0])
    else:
        out[:, 2] = np.cross(out[:, 0], out[:, 1])
    return out


def _offset(centroid, center, semi):
    """Return the unit offset of a region's centroid from its centre, or None when short."""
    offset = np.asarray(centroid, dtype=np.float64) - np.asarray(center, dtype=np.float64)
    finite = np.asarray(semi, dtype=np.float64)
    finite = finite[np.isfinite(finite) & (finite > 0.0)]
    length = float(np.linalg.norm(offset))
    if len(finite) == 0 or not length > OFFSET_RELATIVE * float(finite.mean()):
        return None
    return offset / length


def _plane_extent(points, centroid, rotation):
    """Return ``(center, semi)`` of plane points along ``rotation``'s in-plane axes."""
    local = (points - centroid) @ rotation[:, :2]
    lo, hi = local.min(axis=0), local.max(axis=0)
    center = centroid + rotation[:, :2] @ (0.5 * (lo + hi))
    return center, np.array([0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1]), 0.0])


def _anchored_region(region, mesh, anchors):
    surface_type = SurfaceType(int(region.surface_type))
    if surface_type not in _QUADRIC:
        return region
    semi = np.asarray(region.semi_axes, dtype=np.float64)
    plane = surface_type == SurfaceType.PLANE
    directions = anchors.directions(_offset(region.centroid, region.center, semi))
    rotation = anchored_rotation(region_axes(region), semi, directions, keep_last=plane)
    if not plane:
        return dataclasses.replace(region, rotation=rotation)
    # The extents along the turned in-plane axes (the plane postures' near edges).
    center, semi = _plane_extent(region_vertices(mesh, region),
                                 np.asarray(region.centroid, dtype=np.float64), rotation)
    return dataclasses.replace(region, rotation=rotation, center=center, semi_axes=semi)


def _anchored_frame(frame, region, mesh, anchors):
    if isinstance(frame, CylinderFrame):
        rotation = anchored_rotation(frame.rotation, frame.semi_axes, anchors.directions())
        return dataclasses.replace(frame, rotation=rotation)
    if isinstance(frame, PlaneFrame):
        directions = anchors.directions(_offset(frame.centroid, frame.center, frame.semi_axes))
        rotation = anchored_rotation(frame.rotation, frame.semi_axes, directions,
                                     keep_last=True)
        center, semi = _plane_extent(region_vertices(mesh, region), frame.centroid, rotation)
        return dataclasses.replace(frame, rotation=rotation, center=center, semi_axes=semi)
    return frame


def anchored(region, frame, mesh, anchors):
    """
    Return copies of a region and its frame whose axes are anchored; the fit is unchanged.

    ``region`` a ``surfaces.Region``, ``frame`` None or a ``region_frames`` frame of it,
    ``mesh`` the decomposition's ``CleanMesh``, ``anchors`` an ``Anchors``. Only the axes
    (and, for planes, the extents along the turned in-plane axes) change: the quadric, its
    centre, semi-axes and faces stay.
    """
    out_frame = None if frame is None else _anchored_frame(frame, region, mesh, anchors)
    return _anchored_region(region, mesh, anchors), out_frame
