"""
Contact patches of a soft planar pad pressed into an object, with Winkler stress.

A pad is a rectangle that is brought into contact with the object along its normal until it
first touches the surface, then pressed ``indentation`` further. The pad is a Winkler elastic
foundation: the local pressure is ``stiffness * penetration`` (``stiffness`` in Pa/m), where the
penetration of a point of the pad is how far the undeformed object surface lies beyond the
pressed pad plane there. The patch is the part of the pad with positive penetration.

The quantities of a patch (Sec. VI of Uto et al.; ``docs/design.md``):

- ``area`` of the patch, ``normal_force`` = integral of the pressure,
- the pressure ``centroid`` and ``max_pressure``,
- the torsional eccentricity ``e_n`` = integral(r p) / integral(p) with r the distance from the
  pressure centroid: the ratio of the largest frictional torque about the pad normal to the
  largest tangential friction force (Eq. 13-14), so that the friction ellipsoid of Eq. 12 reads
  ``f_t^2 + tau_n^2 / e_n^2 <= mu^2 p^2``,
- ``e_n_ciocarlie`` = 8/15 sqrt(area / pi): Ciocarlie et al.'s value, which knows only the area
  (for an ellipse with semi-axes a, b it is 8/15 sqrt(a b)).

Two ways to get a patch, both kept:

- ``analytic_patch``: from the principal curvatures of the fitted quadric at the contact point.
  The surface is its second-order Taylor expansion there, so the penetration is
  ``d (1 - u^2/a^2 - v^2/b^2)`` with ``a = sqrt(2 R1 d)``, ``b = sqrt(2 R2 d)``: an ellipse
  (Eq. 15-17), a strip across a cylinder's axis (Eq. 18-19, with the corrected Eq. 19 of
  ``docs/contact_model.md``) or the whole pad on a plane (uniform pressure). When the ideal
  patch sticks out of the finite pad (or out of the covered part of a cylinder), the closed
  forms do not hold and the clipped patch is integrated numerically (polar coordinates,
  closed-form radial integrals, Gauss-Legendre in the angle between the kinks of the boundary;
  accurate to about 1e-10).
- ``MeshContact`` / ``mesh_patch``: from the actual mesh, by casting rays along the pad normal
  from a grid on the pad and integrating the sampled penetration (sub-cell accurate area and force
  at the patch boundary). This covers any shape, clipping and imperfect quadric fits.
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
