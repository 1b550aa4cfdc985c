"""
The pad-tilt grip force of rim grasps (``rims``): their pads' kerns from the grasp pose.

A rim posture puts each pad wholly on the wall (``candidates.rims``), so each patch is the
pad's rectangle and its kern (``mechanics.patch_tilt.kern_vertices``) is known from the
grasp: the pad centres on the closing axis through the contacts' pressure centroids, the
gripper's x and approach axes, half the pad width and length. ``tilt_grip_forces`` returns the
least grip force of such grasps with tilting pads; the weight stage takes the smaller of it and
the point-contact force for rim grasps only (other postures do not guarantee a full patch).
"""

import numpy as np
from quadgrasp_core.grasping.candidates.rims import is_rim_index
from quadgrasp_core.mechanics.contact.patches import e_n_field
from quadgrasp_core.mechanics.patch_tilt import kern_vertices, min_grip_force_tilt

__all__ = ['grasp_kerns', 'tilt_grip_forces', 'tilted']


def tilted(grasps):
    """Return the indices (int64 array) of the grasps that get the pad-tilt force."""
    return np.flatnonzero(is_rim_index(np.array([g.candidate_index for g in grasps],
                                                dtype=np.int64)))


def grasp_kerns(grasp, gripper):
    """Return a grasp's pad kerns, (2, 4, 3) float64 metres (see the module docstring)."""
    rotation = np.asarray(grasp.rotation, dtype=np.float64)
    position = np.asarray(grasp.position, dtype=np.float64)
    closing = rotation[:, 1]
    centres = np.array([position + float((np.asarray(c.centroid) - position) @ closing)
                        * closing for c in grasp.contacts])
    return kern_vertices(centres, np.tile(rotation[:, 0], (2, 1)), np.tile(rotation[:, 2], (2, 1)),
                         0.5 * gripper.pad_width, 0.5 * gripper.pad_length).reshape(2, 4, 3)


def tilt_grip_forces(grasps, context, gripper, params):
    """
    Return (k,) newtons: each grasp's least grip force with tilting pads (inf: none holds).

    ``context``: the ``selection.weight.WeightContext``; ``params``: ``PlanParams``
    (``e_n_model``, ``friction_edges``).
    """
    field = e_n_field(params.e_n_model)
    forces = np.empty(len(grasps))
    rotations = np.array([g.rotation for g in grasps], dtype=np.float64).reshape(-1, 3, 3)
    rings = context.rings(rotations[:, :, 1], rotations[:, :, 0])  # closing, then x axes
    for k, grasp in enumerate(grasps):
        forces[k] = min_grip_force_tilt(
            grasp_kerns(grasp, gripper), [c.normal for c in grasp.contacts],
            rotations[k, :, 0], [getattr(c, field) for c in grasp.contacts],
            gripper.friction_coefficient, context.weight, context.center_of_mass, rings[k],
            n_edges=params.friction_edges,
            max_force=gripper.max_grip_force)
    return forces
