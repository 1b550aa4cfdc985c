"""
Contact patches of a soft planar pad pressed into an object, with Winkler stress.

A pad touches the surface along its normal, is pressed ``indentation`` further, and pushes
back with pressure ``stiffness * penetration`` (Pa/m); the patch is where the penetration is
positive. A patch gives its ``area``, ``normal_force``, pressure ``centroid``, ``max_pressure``
and torsional eccentricity ``e_n`` (and ``e_n_ciocarlie``, the area-only value), which bounds
the soft-finger friction ellipsoid ``f_t^2 + tau_n^2 / e_n^2 <= mu^2 p^2``. Two sources:
``analytic_patch`` (fitted quadric's curvatures, closed forms, clipped pads integrated) and
``MeshContact`` / ``mesh_patch`` (rays cast onto the mesh). Model, closed forms and accuracy:
``docs/contact_model.md``.
"""


from quadgrasp_core.mechanics.contact.analytic import analytic_patch
from quadgrasp_core.mechanics.contact.closed_forms import e_n_ciocarlie, e_n_ciocarlie_from_area
from quadgrasp_core.mechanics.contact.closed_forms import e_n_ellipse_approx, e_n_ellipse_exact
from quadgrasp_core.mechanics.contact.closed_forms import e_n_rectangle, e_n_rectangle_uniform
from quadgrasp_core.mechanics.contact.mesh import DEFAULT_MESH_RESOLUTION, DEFAULT_SEARCH_DISTANCE
from quadgrasp_core.mechanics.contact.mesh import MAX_MESH_CELLS, mesh_patch, MeshContact
from quadgrasp_core.mechanics.contact.mesh import PatchArrays
from quadgrasp_core.mechanics.contact.patches import ContactPatch

__all__ = [
    'ContactPatch', 'MeshContact', 'PatchArrays', 'analytic_patch', 'e_n_ciocarlie',
    'e_n_ellipse_approx', 'e_n_ellipse_exact', 'e_n_rectangle', 'e_n_rectangle_uniform',
    'mesh_patch', 'e_n_ciocarlie_from_area', 'DEFAULT_MESH_RESOLUTION', 'DEFAULT_SEARCH_DISTANCE',
    'MAX_MESH_CELLS',
]
