"""
The weight stage: does each candidate hold the object's weight at the gripper's grip force.

For every candidate, the smallest grip force per finger at which its two soft contacts (the
patches' pressure centroids, the pads' normals, each pad's e_n and the gripper's friction)
hold the object's weight, acting at its centre of mass, for every gravity direction within
``params.gravity_cone`` of the nominal one (``holding.min_grip_force_batch``: a polyhedral
inner approximation of the elliptic soft-finger limit surface, so the force is conservative).
The fingers of a parallel gripper are mechanically coupled (``coupled=True``): the actuator
sets the mean normal force and the mechanism takes up a difference, so a load along the
closing axis is held by unequal normal forces (a rigid, position-held gripper).

The object's mass is ``params.mass`` or its closed volume times ``params.density``; its centre
of mass ``params.center_of_mass`` or the volume centroid. Gravity is ``params.gravity``, else
against the support plane's normal, else -z of the mesh frame.

The force the grasps are checked at is ``check_force``: the gripper's ``grip_force``, or with
``params.auto_grip_force`` the most the planner may recommend, ``max_grip_force`` /
``params.safety_factor``. A returned grasp needs at most ``needed_force_limit``: the force it
closes with over the safety factor. ``recommended_grip_forces``: the force to close with per
grasp (docs/holding.md, "Grip force per grasp").
"""

import dataclasses
import math

import numpy as np
from quadgrasp_core.errors import in_batches, ParameterError
from quadgrasp_core.grasping import pad_tilt
from quadgrasp_core.grasping.params import GRIP_FORCE_SAFETY_FACTOR
from quadgrasp_core.mechanics import holding
from quadgrasp_core.mechanics.contact.patches import e_n_field

#: Standard gravity, m/s^2.
STANDARD_GRAVITY = holding.STANDARD_GRAVITY
# Gravity directions sampled for the cone: the nominal one and a ring of 8 on the cone's edge.
GRAVITY_SAMPLES = 9
# Grasps of the first batch of ``contact_grip_forces`` when a deadline is checked (about 5 ms
# at 8 friction edges, ``errors.BATCH_SECONDS``; later batches as many as took about that).
# 128 rather than 32: a batch costs about 1 ms besides its grasps, and the robustness samples
# of one call (100 to 200) then take 1 or 2 batches instead of 3 to 5 (0.16 -> 0.08 s for the
# weight stage of cloud scenes 1 + 22, the same forces).
WEIGHT_BATCH_FIRST = 128


@dataclasses.dataclass(frozen=True)
class WeightContext:
    """
    The load a request asks the grasps to hold (mesh frame, SI).

    Attributes
    ----------
    mass : float, kg
    center_of_mass : (3,) float64, metres
    gravity : (3,) float64, unit
        Nominal direction of gravity.
    directions : (s, 3) float64, unit
        The nominal direction and the sampled directions of the cone (the ring starts at an
        arbitrary azimuth; the forces use ``rings``, the ring turned to each grasp).
    warning : str
        Why the mass is an estimate ('' when exact or given): an open mesh's convex hull.

    """

    mass: float
    center_of_mass: np.ndarray
    gravity: np.ndarray
    directions: np.ndarray
    warning: str = ''

    @property
    def weight(self):
        """Return the weight, newtons."""
        return self.mass * STANDARD_GRAVITY

    def rings(self, references, fallbacks):
        """
        Return (b, s, 3) unit: ``directions`` per grasp, the ring turned to each grasp.

        ``references`` (b, 3): the closing axes (the first ring direction tilts along it);
        ``fallbacks`` (b, 3): the gripper x axes, where a closing axis is along gravity
        (``holding.gravity_rings``). The cone's half-angle and the ring's size are those of
        ``directions`` (row 0 the nominal, the others on the cone).
        """
        nominal = self.directions[0]
        cone = (math.acos(min(1.0, float(self.directions[1] @ nominal)))
                if len(self.directions) > 1 else 0.0)
        return holding.gravity_rings(nominal, cone, len(self.directions), references,
                                     fallbacks)


def weight_context(graspable, params, support=None):
    """
    Return the ``WeightContext`` of a request.

    ``params``: ``params.PlanParams``; ``support``: the scene's ``SupportPlane`` or None
    (gravity against its normal when ``params.gravity`` is None).
    """
    warning = ''
    if params.mass is None or params.center_of_mass is None:
        try:
            props = graspable.mass_at(params.density)
        except ParameterError:
            props = None
        if props is None and (params.mass is None or params.center_of_mass is None):
            raise ParameterError(
                'the mesh encloses no volume to estimate its mass and centre of mass from: '
                'send the mass (kg) and the centre of mass')
        warning = props.warning if params.mass is None else ''
    mass = float(params.mass) if params.mass is not None else float(props.mass)
    com = (np.asarray(params.center_of_mass, dtype=np.float64)
           if params.center_of_mass is not None else np.asarray(props.center_of_mass))
    if params.gravity is not None:
        gravity = np.asarray(params.gravity, dtype=np.float64)
    elif support is not None:
        gravity = -np.asarray(support.normal, dtype=np.float64)
    else:
        gravity = np.array([0.0, 0.0, -1.0])
    directions = holding.gravity_directions(gravity, params.gravity_cone,
                                            samples=GRAVITY_SAMPLES)
    return WeightContext(mass=mass, center_of_mass=com, gravity=gravity,
                         directions=directions, warning=warning)


def contact_arrays(grasps, e_n_model):
    """
    Return the contact arrays of grasps for ``holding``.

    Returns ``points (k, 2, 3)`` metres (pressure centroids), ``normals (k, 2, 3)`` (the pad
    normals, into the object), ``e_n (k, 2)`` metres (the model's) and ``tangents (k, 3)``
    (the gripper x axes).
    """
    field = e_n_field(e_n_model)
    points = np.array([[c.centroid for c in g.contacts] for g in grasps], dtype=np.float64)
    normals = np.array([[c.normal for c in g.contacts] for g in grasps], dtype=np.float64)
    e_n = np.array([[getattr(c, field) for c in g.contacts] for g in grasps], dtype=np.float64)
    tangents = np.array([np.asarray(g.rotation)[:, 0] for g in grasps], dtype=np.float64)
    return (points.reshape(-1, 2, 3), normals.reshape(-1, 2, 3), e_n.reshape(-1, 2),
            tangents.reshape(-1, 3))


def min_grip_forces(grasps, context, gripper, params, friction=None, deadline=None):
    """
    Return (k,) newtons: the least grip force per finger that holds the load, per grasp.

    ``inf`` where no force up to the gripper's ``max_grip_force`` holds every direction of the
    cone. ``friction``: (k,) coefficients (default the gripper's). ``deadline``: as for
    ``contact_grip_forces``. Rim grasps (``pad_tilt.tilted``) at the gripper's friction take the
    smaller of that force and their pads' tilt force (``pad_tilt.tilt_grip_forces``).
    """
    if not grasps:
        return np.zeros(0)
    points, normals, e_n, tangents = contact_arrays(grasps, params.e_n_model)
    forces = contact_grip_forces(points, normals, e_n, tangents, context, gripper, params,
                                 friction=friction, deadline=deadline)
    # Rim grasps: their pads also resist tilting (grasping.pad_tilt, at the gripper's friction).
    rims = pad_tilt.tilted(grasps) if friction is None else np.zeros(0, dtype=np.int64)
    if len(rims):
        forces[rims] = np.minimum(forces[rims], pad_tilt.tilt_grip_forces(
            [grasps[i] for i in rims], context, gripper, params))
    return forces


def tilt_factors(grasps, context, gripper, params):
    """
    Return (k,) float64 in (0, 1]: each grasp's pad-tilt force over its point-contact force.

    For rim grasps (``pad_tilt.tilted``) the ratio of their ``min_grip_force`` (the smaller of
    the two models) to the point-contact force of their contacts, both over the gravity cone;
    1 for other grasps and where the point force is not finite. In the rim closed form
    (docs/holding.md, "Pad tilt") the ratio is ``mu w / (mu w + 2 k)``, independent of the load
    and its lever, so the robustness samples of a rim grasp scale their point-contact forces by
    it instead of solving the tilt LP per sample.
    """
    out = np.ones(len(grasps))
    rims = pad_tilt.tilted(grasps)
    if len(rims):
        chosen = [grasps[i] for i in rims]
        point = contact_grip_forces(*contact_arrays(chosen, params.e_n_model), context, gripper,
                                    params)
        tilt = np.array([g.min_grip_force for g in chosen], dtype=np.float64)
        with np.errstate(invalid='ignore', divide='ignore'):
            ratio = tilt / point
        out[rims] = np.where(np.isfinite(ratio) & (ratio > 0.0), np.minimum(ratio, 1.0), 1.0)
    return out


def contact_grip_forces(points, normals, e_n, tangents, context, gripper, params,
                        friction=None, center_of_mass=None, deadline=None):
    """
    Return (k,) newtons: ``min_grip_forces`` for contact arrays (those of ``contact_arrays``).

    ``friction``: float or (k,) coefficients (default the gripper's); ``center_of_mass``:
    (3,) or (k, 3) metres (default the context's), for callers that move the contacts
    (``robustness``). ``deadline`` (an absolute ``time.perf_counter()`` time, an
    ``errors.Deadline`` or None: the thread's ambient one) is checked between batches of
    grasps (``errors.in_batches``; thousands of robustness samples take seconds), raising
    ``PlanningTimeout``; the forces do not depend on the batching.
    """
    n = len(points)
    if n == 0:
        return np.zeros(0)
    mu = gripper.friction_coefficient if friction is None else friction
    com = context.center_of_mass if center_of_mass is None else center_of_mass
    per_grasp_mu = np.ndim(mu) == 1 and len(mu) == n
    per_grasp_com = np.ndim(com) == 2 and len(com) == n
    forces = np.empty(n)

    def solve(lo, hi):
        part = slice(lo, hi)
        # The cone's ring turned to each grasp's closing axis (per batch, so a deadline is met
        # however many grasps): the forces do not depend on how object, plane and gravity are
        # turned in the mesh frame.
        directions = context.rings(points[part, 1] - points[part, 0], tangents[part])
        result = holding.min_grip_force_batch(
            points[part], normals[part], e_n[part], mu[part] if per_grasp_mu else mu,
            context.weight, com[part] if per_grasp_com else com, directions,
            n_edges=params.friction_edges, max_force=gripper.max_grip_force,
            tangents=tangents[part], coupled=True)
        forces[part] = np.asarray(result.force, dtype=np.float64)

    in_batches(n, deadline, 'the weight stage (minimum grip forces)', solve, WEIGHT_BATCH_FIRST)
    return forces


def check_force(gripper, params):
    """
    Return newtons: the grip force per finger the grasps are checked and scored at.

    The gripper's ``grip_force``; with ``params.auto_grip_force`` its ``max_grip_force`` /
    ``params.safety_factor`` (a grasp needing at most this gets a recommended force within
    ``max_grip_force``).
    """
    if params.auto_grip_force:
        return float(gripper.max_grip_force) / params.safety_factor
    return float(gripper.grip_force)


def needed_force_limit(gripper, params):
    """
    Return newtons: the most grip force per finger a returned grasp may need.

    The force the gripper closes with over ``params.safety_factor``: ``grip_force`` / factor,
    or in auto mode ``max_grip_force`` / factor (``check_force``). Either way a returned
    grasp's nominal recommended force is within the force the gripper closes with.
    """
    closing = gripper.max_grip_force if params.auto_grip_force else gripper.grip_force
    return float(closing) / params.safety_factor


def recommended_grip_forces(needed, gripper, factor=GRIP_FORCE_SAFETY_FACTOR):
    """
    Return (k,) float64 newtons: the force to close with for the forces grasps need.

    ``needed`` : (k,) float64 newtons, each grasp's largest minimum grip force (nominal and
    surviving robustness samples). The result is ``factor`` (``PlanParams.safety_factor``)
    times it, at least the gripper's ``min_grip_force`` (the least it can be set to) and at
    most its ``max_grip_force``; NaN where ``needed`` is not finite (no force holds).
    """
    needed = np.asarray(needed, dtype=np.float64)
    forces = np.clip(float(factor) * needed, float(gripper.min_grip_force),
                     float(gripper.max_grip_force))
    return np.where(np.isfinite(needed), forces, np.nan)
