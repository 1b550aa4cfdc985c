"""
Near-cylinders: a central quadric fitted to one view that is a cylinder in all but name.

``near_cylinder`` takes a decomposition region (``decomposition.surfaces.Region``) and its
mesh and returns the circular cylinder the region's quadric approximates over its extent, or
None. The completion (``clouds.completion.confident_regions``) asks it for a region whose own
quadric predicts nothing. The rule and its measurements are in docs/clouds.md.
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core.decomposition.surfaces import SurfaceType

# A near-cylindrical region's side: faces whose normal lies within this angle (degrees) of
# perpendicular to the axis.
SIDE_DEGREES = 30.0


def near_cylinder(region, mesh, tolerance):
    """
    Return a central quadric's region as the circular cylinder it approximates, or None.

    An ellipsoid, hyperboloid or cone ``u x^2 + v y^2 + w z^2 = k`` (k = 1; a cone: 0), z its
    axis (the semi-axis of the odd sign, an ellipsoid's longest), has elliptic cross-sections
    of semi-axes ``sqrt((k - w z^2) / u)`` along z. When over the region's extent along z
    they change by at most ``tolerance`` (m), the region is a cylinder about that axis: the
    visible half of a lying can fits a hyperboloid whose waist lies beyond its end, of a
    slightly tapered one an ellipsoid 1.7 m long, and neither closes anything. Its
    cross-section is the circle fitted to the region's side vertices projected along the axis
    (least squares, Kasa's algebraic fit: one view fixes an ellipse's unseen axis badly, the
    hyperboloid's read 60 by 39 mm on a can of 33), its ``fit_error`` that circle's RMS
    radial residual relative to the mesh's scale, its centre the middle of the extent.
    """
    kind = region.surface_type
    if kind not in (SurfaceType.ELLIPSOID, SurfaceType.HYPERBOLOID_ONE_SHEET,
                    SurfaceType.HYPERBOLOID_TWO_SHEETS, SurfaceType.ELLIPTIC_CONE):
        return None
    uvw = np.asarray(region.uvw, dtype=np.float64)
    if not np.isfinite(uvw).all() or np.any(uvw == 0.0):
        return None
    negative = uvw < 0.0
    odd = negative if negative.sum() == 1 else ~negative
    axis = int(np.flatnonzero(odd)[0]) if odd.sum() == 1 else int(np.argmin(uvw))
    others = [i for i in range(3) if i != axis]
    # The side only: faces turned more than SIDE_DEGREES towards the axis are an end's
    # rounded rim, which would carry the solid past the seen end face.
    faces = region.face_indices[np.abs(mesh.face_normals[region.face_indices]
                                       @ region.rotation[:, axis])
                                <= math.sin(math.radians(SIDE_DEGREES))]
    if len(faces) == 0:
        return None
    corners = mesh.vertices[np.unique(mesh.faces[faces])]
    local = (corners - region.center) @ region.rotation
    along = local[:, axis]
    level = 0.0 if kind == SurfaceType.ELLIPTIC_CONE else 1.0
    squares = np.array([along.min() ** 2, along.max() ** 2])
    if along.min() < 0.0 < along.max():
        squares = np.append(squares, 0.0)
    sections = (level - uvw[axis] * squares[:, None]) / uvw[others]
    if np.any(sections <= 0.0):
        return None
    semi = np.sqrt(sections)
    if float((semi.max(axis=0) - semi.min(axis=0)).max()) > tolerance:
        return None
    flat = local[:, others]
    design = np.column_stack([flat, np.ones(len(flat))])
    solution = np.linalg.lstsq(design, np.einsum('ij,ij->i', flat, flat), rcond=None)[0]
    centre = 0.5 * solution[:2]
    radius = math.sqrt(max(float(solution[2] + centre @ centre), 0.0))
    if radius == 0.0:
        return None
    residual = np.linalg.norm(flat - centre, axis=1) - radius
    rotation = region.rotation[:, others + [axis]]
    if np.linalg.det(rotation) < 0.0:
        rotation[:, 0] = -rotation[:, 0]
    middle = 0.5 * float(along.min() + along.max())
    offset = region.rotation[:, others] @ centre + middle * region.rotation[:, axis]
    return dataclasses.replace(
        region, surface_type=SurfaceType.ELLIPTIC_CYLINDER, face_indices=faces,
        area=float(mesh.face_areas[faces].sum()), rotation=rotation,
        center=region.center + offset, semi_axes=np.array([radius, radius, np.inf]),
        uvw=np.array([radius ** -2, radius ** -2, 0.0]), length=float(np.ptp(along)),
        fit_error=float(np.sqrt(np.mean(residual ** 2)) / mesh.scale))
